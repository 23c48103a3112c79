"""Registration before and after the seeded RANSAC (useek.baselines.registration), in one run.

"open3d" is the former global stage, Open3D's ``registration_ransac_based_on_feature_matching``
(mutual filter, edge-length 0.9 and distance checkers, 100 000 iterations, confidence 0.999),
which does not repeat run to run even when seeded (isl-org/Open3D#7475); "seeded" is
:func:`useek.baselines.registration.register` as it is now. Both use the same Open3D
downsampling, normals, FPFH features and point-to-point ICP.

For each category, the first ``--count`` test shapes (by model id) of a KeypointNet-format root,
each moved by a seeded random SE(3) transform (``default_rng([seed, i])``, for each of ``--seeds``),
are registered in two cases:

* ``same``: two disjoint random halves of the shape's cloud, one moved, registered onto the other;
* ``template``: the moved test cloud registered onto the category's template (its first training
  shape), as the "Skeleton Merger w/ ICP" keypoint row does. The frames of KeypointNet shapes of
  a category are aligned, so the moved cloud's true pose is still known.

A registration succeeds when the rotation of ``transform @ T`` (the identity for a perfect
registration) is under 0.2 rad. The time is the median wall time of one ``register`` call. Each
call is made twice and the two transforms compared (``np.array_equal``); a hash of all seeded
transforms lets two runs be compared too.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/registration_ransac.py \\
        --data data/procedural --categories airplane knife --count 20 --seeds 0 1 2 [--out report.json]

(generate a root with ``useek generate --category airplane --count 60 --out DIR --seed 0`` if
there is none). Timings depend on the machine and whatever else runs on it: compare only numbers
from the same run.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from useek.baselines.registration import RegistrationResult, RegistrationSettings, register  # noqa: E402
from useek.data.keypointnet import load_category  # noqa: E402
from useek.geometry.normalization import normalize_unit_sphere  # noqa: E402
from useek.geometry.transforms import apply_transform, make_transform, random_transform, rotation_angle  # noqa: E402
from useek.geometry.validation import as_cloud  # noqa: E402

SUCCESS_RAD = 0.2


def register_open3d_ransac(source: np.ndarray, target: np.ndarray, settings: RegistrationSettings | None = None) -> RegistrationResult:
    """The former ``register``: Open3D's RANSAC on FPFH matches, then Open3D's ICP."""
    import open3d as o3d

    s = settings or RegistrationSettings()
    src, src_norm = normalize_unit_sphere(as_cloud(source, min_points=8, name="source"))
    tgt, tgt_norm = normalize_unit_sphere(as_cloud(target, min_points=8, name="target"))
    reg = o3d.pipelines.registration
    o3d.utility.random.seed(int(s.seed))

    def pcd_features(points):
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        down = pcd.voxel_down_sample(s.voxel)
        down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=s.normal_radius * s.voxel, max_nn=30))
        fpfh = reg.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(radius=s.feature_radius * s.voxel, max_nn=100))
        return down, fpfh

    src_down, src_f = pcd_features(src)
    tgt_down, tgt_f = pcd_features(tgt)
    coarse = reg.registration_ransac_based_on_feature_matching(
        src_down, tgt_down, src_f, tgt_f, True, s.ransac_distance * s.voxel,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(s.ransac_distance * s.voxel)],
        reg.RANSACConvergenceCriteria(s.ransac_iterations, s.confidence),
    )
    fine = reg.registration_icp(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src)), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt)),
        s.icp_distance * s.voxel, np.asarray(coarse.transformation), reg.TransformationEstimationPointToPoint(),
    )
    T = np.asarray(fine.transformation, dtype=np.float64)
    R, tau = T[:3, :3], T[:3, 3]
    t = tgt_norm.center + tgt_norm.scale * tau - R @ src_norm.center
    return RegistrationResult(make_transform(R, t), float(fine.fitness), float(fine.inlier_rmse) * tgt_norm.scale)


METHODS = {"open3d": register_open3d_ransac, "seeded": register}


def cases(root: str, category: str, count: int, seed: int):
    """``(case, model_id, source, target, T)`` with ``source = T(truth)``, target in the canonical frame."""
    shapes = sorted(load_category(root, category, split="test", semantic_ids=None).shapes, key=lambda s: s.model_id)[:count]
    train = sorted(load_category(root, category, split="train", semantic_ids=None).shapes, key=lambda s: s.model_id)
    template = train[0].points.astype(np.float64)
    for i, shape in enumerate(shapes):
        P = shape.points.astype(np.float64)
        T = random_transform(np.random.default_rng([seed, i]))
        half = np.random.default_rng([seed, i, 1]).permutation(len(P))
        a, b = P[half[: len(P) // 2]], P[half[len(P) // 2 :]]
        yield "same", shape.model_id, apply_transform(T, a), b, T
        yield "template", shape.model_id, apply_transform(T, P), template, T


def _version(module: str) -> str:
    import importlib

    return importlib.import_module(module).__version__


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--categories", nargs="+", default=["airplane", "knife"])
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--out", default=None, help="write the report as JSON here")
    args = ap.parse_args(argv)
    rows: dict[tuple[str, str, str], dict[str, list]] = {}
    digest = hashlib.sha256()
    items = [(c, item) for seed in args.seeds for c in args.categories for item in cases(args.data, c, args.count, seed)]
    for category, (case, model_id, source, target, T) in items:
        for name, fn in METHODS.items():
            row = rows.setdefault((category, case, name), {"ok": [], "err": [], "sec": [], "repeat": []})
            t0 = time.perf_counter()
            first = fn(source, target)
            row["sec"].append(time.perf_counter() - t0)
            second = fn(source, target)
            err = rotation_angle((first.transform @ T)[:3, :3])
            row["err"].append(err)
            row["ok"].append(err < SUCCESS_RAD)
            row["repeat"].append(bool(np.array_equal(first.transform, second.transform)))
            if name == "seeded":
                digest.update(first.transform.tobytes())
        print(f"{category} {case} {model_id}: " + ", ".join(
            f"{n} {rows[(category, case, n)]['err'][-1]:.3f} rad" for n in METHODS), file=sys.stderr, flush=True)
    report = {
        "command": " ".join(["benchmarks/registration_ransac.py", *(argv if argv is not None else sys.argv[1:])]),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "versions": {"open3d": _version("open3d"), "numpy": np.__version__, "scipy": _version("scipy")},
        "success_rad": SUCCESS_RAD,
        "seeded_transforms_sha256": digest.hexdigest(),
        "rows": [],
    }
    print(f"| category | case | global stage | success (< {SUCCESS_RAD} rad) | median rot. error (rad) | median s / call | identical on repeat |")
    print("|---|---|---|---|---|---|---|")
    for (category, case, name), r in rows.items():
        n = len(r["ok"])
        entry = {
            "category": category, "case": case, "method": name, "n": n, "success": int(sum(r["ok"])),
            "median_rotation_error": statistics.median(r["err"]), "median_seconds": statistics.median(r["sec"]),
            "mean_seconds": statistics.fmean(r["sec"]), "identical_on_repeat": int(sum(r["repeat"])),
        }
        report["rows"].append(entry)
        print(f"| {category} | {case} | {name} | {entry['success']}/{n} | {entry['median_rotation_error']:.3f} | "
              f"{entry['median_seconds']:.3f} | {entry['identical_on_repeat']}/{n} |")
    print(f"seeded transforms sha256: {digest.hexdigest()}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=2)
            f.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
