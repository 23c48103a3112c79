"""NDF pose search beside USEEK inference, timed in one process on the same clouds.

For ``--shapes`` test shapes of a category, each shape's complete cloud (metres) is moved by a
seeded random pose; on it are timed the shipped USEEK student's keypoint detection and, for every
``--ndf STARTS,QUERIES,ITERATIONS`` setting, the NDF search of the shape's own object query
(encoded on the shape in its canonical pose, so the true answer is the pose itself). Reported per
setting: mean seconds per search, the NDF / USEEK ratio, and the median rotation error of the
pose found. One untimed call of each comes first (one-off costs).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/ndf_pose_timing.py --run runs/ndf_v2/knife \\
        --data data/procedural --category knife --shapes 2 --ndf 4,200,150 --ndf 10,500,500
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import torch

from ndf_self_transfer import metric_cloud, pose_error
from useek.baselines.ndf.pose import NDFPoseFinder, NDFPoseSettings
from useek.baselines.ndf.training import load_ndf
from useek.data.keypointnet import load_category
from useek.detector import Detector
from useek.geometry import random_transform
from useek.provenance import script_provenance


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="useek ndf train run folder")
    parser.add_argument("--data", required=True, help="procedural data root")
    parser.add_argument("--category", required=True)
    parser.add_argument("--shapes", type=int, default=2)
    parser.add_argument("--ndf", action="append", required=True, help="STARTS,QUERIES,ITERATIONS; repeat")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    net, _ = load_ndf(args.run, args.category)
    detector = Detector.load(args.category, category=args.category)
    shapes = list(load_category(args.data, args.category, split="test", semantic_ids=None).shapes)[: args.shapes]
    warm = metric_cloud(args.data, shapes[0])  # first calls pay one-off costs: not timed
    detector.detect(warm)
    NDFPoseFinder(net, NDFPoseSettings(starts=1, queries=8, iterations=1)).find(warm, NDFPoseFinder(net).encode_object(warm))
    useek_s: list[float] = []
    ndf: dict[str, dict[str, list[float]]] = {s: {"seconds": [], "rot_err_rad": []} for s in args.ndf}
    for i, shape in enumerate(shapes):
        canonical = metric_cloud(args.data, shape)
        pose = random_transform(i, translation_range=0.2)
        cloud = canonical @ pose[:3, :3].T + pose[:3, 3]
        start = time.perf_counter()
        detector.detect(cloud)
        useek_s.append(time.perf_counter() - start)
        for setting in args.ndf:
            starts, queries, iterations = (int(v) for v in setting.split(","))
            finder = NDFPoseFinder(net, NDFPoseSettings(starts=starts, queries=queries, iterations=iterations))
            query = finder.encode_object(canonical)
            found, _, seconds = finder.find(cloud, query)
            ndf[setting]["seconds"].append(seconds)
            ndf[setting]["rot_err_rad"].append(pose_error(found, pose @ query.reference)[1])
            print(f"shape {i} ndf {setting}: {seconds:.1f} s", file=sys.stderr, flush=True)
    useek_mean = statistics.fmean(useek_s)
    summary = {
        setting: {
            "ndf_seconds": statistics.fmean(v["seconds"]),
            "ratio": statistics.fmean(v["seconds"]) / useek_mean,
            "median_rot_err_rad": statistics.median(v["rot_err_rad"]),
        }
        for setting, v in ndf.items()
    }
    print(json.dumps({**script_provenance(sys.argv), "category": args.category, "shapes": len(shapes), "threads": args.threads, "useek_seconds": useek_mean, "settings": summary}, indent=1))


if __name__ == "__main__":
    main()
