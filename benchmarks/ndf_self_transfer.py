"""How well a trained NDF's pose search recovers object motion, without physics.

For ``--shapes`` test shapes of one category (in metres), each shape is put in two seeded random
SE(3) poses A and B and observed as a complete cloud (``--view complete``) or as four depth
cameras in a ring see it (``--view ring``, what the simulator's cameras give). Query clouds are
encoded on a demo: the shape itself in its canonical pose (``--demo self``) or the first train
shape (``--demo other``, as in the simulator), and searched for on both observations
(``NDFPoseFinder.find``, the settings given):

* ``object``: the demo object's own points about its centroid (the frame of ``--method ndf-object``);
* ``gripper``: the gripper box at a surface point of the demo, identity orientation (the pick, and
  the frame of ``--method ndf``).

Reported per query: the error of the relative motion found between A and B (found_B @ inv(found_A)
against B @ inv(A), translation of the query frame in metres and rotation angle in radians): the
error the place inherits, with the axis of that rotation error in the query's frame (both query
frames are the demo's canonical axes). Also the absolute error on A: the found frame against the
demo's query frame moved by A. With ``--demo self`` that is the motion of the demo itself; with
``--demo other`` it is the category-level transfer that the simulator's pick relies on (the
category's shapes share their canonical axes, so its rotation part is meaningful; its position
part also holds the two shapes' difference). Both with the final L1 distance and the seconds per
search.

Whether a wrong relative motion is the search's fault or the descriptors': each search's answer
is carried to the other observation (found_A moved by B @ inv(A), and back) and its L1 distance
there is compared with what that search found. A carried answer more than 1 % below the distance
found (``search_missed``; the margin keeps out the float noise of equal answers) means that the
search stopped in a worse minimum than one that exists. When neither is lower, both searches
found their best, and the descriptors of the two observations disagree.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/ndf_self_transfer.py --run runs/ndf/airplane \\
        --data data/procedural --category airplane [--shapes 8] [--ndf 4,200,150] \\
        [--demo self|other] [--view complete|ring]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

import numpy as np
import torch

from useek.baselines.ndf.pose import NDFPoseFinder, NDFPoseSettings
from useek.baselines.ndf.training import load_ndf
from useek.data.keypointnet import load_category
from useek.data.synthetic.dataset import procedural_mesh, procedural_meta
from useek.geometry import random_transform
from useek.geometry.transforms import invert_transform, make_transform
from useek.provenance import script_provenance
from useek.geometry.transforms import pose_error
from useek.training.views import render_partial_view


def metric_cloud(data: str, shape) -> np.ndarray:
    """The shape's complete 2048-point cloud in metres (its canonical pose)."""
    norm = procedural_meta(data, shape.class_id, shape.model_id)["normalization"]
    return shape.points.astype(np.float64) * norm["scale"] + np.asarray(norm["center"])


def observe(data: str, shape, pose: np.ndarray, view: str, rng: np.random.Generator) -> np.ndarray:
    """The shape moved by ``pose`` as a complete cloud or a four-camera ring view."""
    if view == "complete":
        cloud = metric_cloud(data, shape)
    else:
        mesh = procedural_mesh(data, shape.class_id, shape.model_id, frame="metric")
        moved = np.asarray(mesh.vertices) @ pose[:3, :3].T + pose[:3, 3]
        return render_partial_view(moved, np.asarray(mesh.faces), "ring", 2048, rng)
    return cloud @ pose[:3, :3].T + pose[:3, 3]


#: a carried answer must beat the found one by this fraction of its distance to count as missed
SEARCH_MARGIN = 0.01


def transferred(row: dict) -> bool:
    """Whether a row's relative motion is right: within 5 cm and 0.2 rad."""
    return row["rel_pos_err_m"] < 0.05 and row["rel_rot_err_rad"] < 0.2


def error_axis(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Unit axis, in the frame of ``truth``, of the rotation taking ``truth`` to ``found``."""
    from scipy.spatial.transform import Rotation

    rotvec = Rotation.from_matrix(truth[:3, :3].T @ found[:3, :3]).as_rotvec()
    return rotvec / max(float(np.linalg.norm(rotvec)), 1e-12)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="useek ndf train run folder")
    parser.add_argument("--data", required=True, help="procedural data root")
    parser.add_argument("--category", required=True)
    parser.add_argument("--shapes", type=int, default=8)
    parser.add_argument("--ndf", default="4,200,150", help="STARTS,QUERIES,ITERATIONS")
    parser.add_argument("--demo", choices=("self", "other"), default="self")
    parser.add_argument("--view", choices=("complete", "ring"), default="complete")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    starts, queries, iterations = (int(v) for v in args.ndf.split(","))
    net, _ = load_ndf(args.run, args.category)
    if net.config.radius is not None:
        raise SystemExit(f"{args.run}: a run with a fixed input scale (--radius) needs clouds in metres; this script reads the datasets' clouds, which are not")
    finder = NDFPoseFinder(net, NDFPoseSettings(starts=starts, queries=queries, iterations=iterations))
    tests = list(load_category(args.data, args.category, split="test", semantic_ids=None).shapes)[: args.shapes]
    other = metric_cloud(args.data, list(load_category(args.data, args.category, split="train", semantic_ids=None).shapes)[0])
    rows = []
    for i, shape in enumerate(tests):
        rng = np.random.default_rng(i)
        demo = metric_cloud(args.data, shape) if args.demo == "self" else other
        A, B = random_transform(2 * i, translation_range=0.2), random_transform(2 * i + 1, translation_range=0.2)
        seen_a, seen_b = observe(args.data, shape, A, args.view, rng), observe(args.data, shape, B, args.view, rng)
        grip = make_transform(None, demo[rng.integers(len(demo))])
        for kind, query in (("object", finder.encode_object(demo)), ("gripper", finder.encode_gripper(demo, grip))):
            found_a, l1_a, s_a = finder.find(seen_a, query)
            found_b, l1_b, s_b = finder.find(seen_b, query)
            row = {"shape": shape.model_id, "query": kind, "l1": (l1_a + l1_b) / 2, "seconds": (s_a + s_b) / 2}
            # the query frame's motion from A to B, found against true
            carried_b, carried_a = B @ invert_transform(A) @ found_a, A @ invert_transform(B) @ found_b
            row["rel_pos_err_m"], row["rel_rot_err_rad"] = pose_error(found_b, carried_b)
            row["rel_rot_axis"] = error_axis(found_b, carried_b).round(3).tolist()
            row["l1_found"] = [l1_a, l1_b]
            row["l1_carried"] = [finder.distance(seen_a, query, carried_a), finder.distance(seen_b, query, carried_b)]
            row["search_missed"] = any(c < (1 - SEARCH_MARGIN) * f for c, f in zip(row["l1_carried"], row["l1_found"]))
            row["pos_err_m"], row["rot_err_rad"] = pose_error(found_a, A @ query.reference)
            rows.append(row)
    summary = {}
    for kind in ("object", "gripper"):
        mine = [r for r in rows if r["query"] == kind]
        summary[kind] = {
            "median_rel_pos_err_m": statistics.median(r["rel_pos_err_m"] for r in mine),
            "median_rel_rot_err_rad": statistics.median(r["rel_rot_err_rad"] for r in mine),
            "rel_within_0.05m_0.2rad": sum(map(transferred, mine)) / len(mine),
            "mean_seconds": statistics.fmean(r["seconds"] for r in mine),
        }
        wrong = [r for r in mine if not transferred(r)]
        summary[kind]["wrong"] = len(wrong)
        summary[kind]["wrong_where_the_search_missed"] = sum(r["search_missed"] for r in wrong)
        summary[kind]["median_rot_err_rad"] = statistics.median(r["rot_err_rad"] for r in mine)
    print(json.dumps({**script_provenance(sys.argv), "category": args.category, "ndf": args.ndf, "demo": args.demo, "view": args.view, "shapes": len(tests), "summary": summary, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
