"""How well a trained NDF recovers the motion of the demo object itself (no physics, no camera).

For ``--shapes`` test shapes of one category, in metres: the complete cloud is moved by a
seeded random SE(3) transform T, and the pose search (``NDFPoseFinder.find``, the settings
given) looks for two query clouds encoded on the unmoved cloud:

* ``object``: the object's own points about its centroid (what the simulator's place uses);
* ``gripper``: the gripper box at a surface point (what the pick uses), identity orientation.

Each found pose implies an object motion (found @ inv(reference)); the error against T is
reported (translation in metres, rotation angle in radians), with the final L1 distance and the
seconds per search. The demo object is its own best case: a method that fails here fails on new
instances too. The gripper box only sees its neighbourhood, so its rotation is weakly
determined; the object query sees the whole shape.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/ndf_self_transfer.py --run runs/ndf/airplane \\
        --data data/procedural --category airplane [--shapes 8] [--ndf 4,200,150]
"""

from __future__ import annotations

import argparse
import json
import statistics

import numpy as np
import torch

from useek.baselines.ndf.pose import NDFPoseFinder, NDFPoseSettings
from useek.baselines.ndf.training import load_ndf
from useek.data.keypointnet import load_category
from useek.data.synthetic.dataset import procedural_meta
from useek.geometry import random_transform
from useek.geometry.transforms import invert_transform, make_transform, rotation_angle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="useek ndf train run folder")
    parser.add_argument("--data", required=True, help="procedural data root")
    parser.add_argument("--category", required=True)
    parser.add_argument("--shapes", type=int, default=8)
    parser.add_argument("--ndf", default="4,200,150", help="STARTS,QUERIES,ITERATIONS")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    starts, queries, iterations = (int(v) for v in args.ndf.split(","))
    net, _ = load_ndf(args.run, args.category)
    finder = NDFPoseFinder(net, NDFPoseSettings(starts=starts, queries=queries, iterations=iterations))
    data = load_category(args.data, args.category, split="test", semantic_ids=None)
    rows = []
    for i, shape in enumerate(list(data.shapes)[: args.shapes]):
        meta = procedural_meta(args.data, shape.class_id, shape.model_id)
        cloud = shape.points.astype(np.float64) * meta["normalization"]["scale"] + np.asarray(meta["normalization"]["center"])
        T = random_transform(i, translation_range=0.2)
        moved = cloud @ T[:3, :3].T + T[:3, 3]
        grip = make_transform(None, cloud[np.random.default_rng(i).integers(len(cloud))])
        for kind, query in (("object", finder.encode_object(cloud)), ("gripper", finder.encode_gripper(cloud, grip))):
            found, dist, seconds = finder.find(moved, query)
            motion = found @ invert_transform(query.reference)
            rows.append({
                "shape": shape.model_id, "query": kind, "l1": dist, "seconds": seconds,
                # the error of the query frame itself (the grasp, or the object's centroid frame)
                "pos_err_m": float(np.linalg.norm(found[:3, 3] - (T @ query.reference)[:3, 3])),
                "rot_err_rad": rotation_angle(motion[:3, :3].T @ T[:3, :3]),
            })
    summary = {}
    for kind in ("object", "gripper"):
        mine = [r for r in rows if r["query"] == kind]
        summary[kind] = {
            "median_pos_err_m": statistics.median(r["pos_err_m"] for r in mine),
            "median_rot_err_rad": statistics.median(r["rot_err_rad"] for r in mine),
            "within_0.02m_0.2rad": sum(r["pos_err_m"] < 0.02 and r["rot_err_rad"] < 0.2 for r in mine) / len(mine),
            "mean_seconds": statistics.fmean(r["seconds"] for r in mine),
        }
    print(json.dumps({"category": args.category, "ndf": args.ndf, "shapes": args.shapes, "summary": summary, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
