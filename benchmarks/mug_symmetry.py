"""Why the mug's rim defeats a Skeleton Merger teacher, and what can be evaluated (not a test).

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/mug_symmetry.py --data data/procedural --model mug \\
        [--teacher runs/teacher_diag/mug/k12_s0_e15] --out docs/results/teacher/mug

The procedural (and KeypointNet) mug annotates rim and base points on the diagonals (45 degrees
either side of the handle plane), plus the handle's top, middle and bottom. A round rim and a
round base have no geometric feature at the diagonals, so a detector's channel can land anywhere
on the circle; only the handle, and the rim and base points in the handle plane, are marked by
the shape. For the shipped student (and a teacher run, if given) this measures on the test split:

1. per annotated id (all 11): recall within 0.1 x span of the nearest channel, and the median
   distance (SE(3) for the student, canonical clouds for the teacher);
2. for the rim and base ids: the azimuth of the nearest channel about the body axis, relative to
   the id's own azimuth (degrees): spread over the whole circle means the channel has no cue;
3. mIoU on the handle ids (8, 9, 10) with as many channels, the best on the validation split:
   what a mug detector can be asked for.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _azimuth(points: np.ndarray) -> np.ndarray:
    """Angle about the mug's y axis (its frame: y up), degrees."""
    return np.degrees(np.arctan2(points[..., 2], points[..., 0]))


def _per_id(method, shapes, transform: bool) -> dict:
    from useek.evaluation import evaluate_method
    from useek.evaluation.protocol import THRESHOLD_FACTOR
    from useek.geometry.transforms import apply_transform, invert_transform

    r = evaluate_method(method, shapes, "mug", "test", 0, transform)
    out = {}
    for j in range(r.gt.shape[1]):
        d = np.linalg.norm(r.pred - r.gt[:, j : j + 1], axis=-1)  # (S, K)
        nearest = d.argmin(axis=1)
        spans = np.array([s.canonical_span() for s in shapes])
        dist = d.min(axis=1) / spans
        # azimuth error in each shape's canonical frame, about its body axis (the mean of rim and base ids)
        az = []
        for i, s in enumerate(shapes):
            back = apply_transform(invert_transform(r.transforms[i]), r.pred[i, nearest[i]][None])[0]
            axis = s.keypoints_xyz[:8].mean(axis=0)
            a = _azimuth((back - axis)[None])[0] - _azimuth((s.keypoints_xyz[j] - axis)[None])[0]
            az.append((a + 180.0) % 360.0 - 180.0)
        out[int(shapes[0].semantic_ids[j])] = {
            "recall": float(np.mean(dist <= THRESHOLD_FACTOR)),
            "median_distance": float(np.median(dist)),
            "azimuth_error_iqr": [float(np.percentile(az, 25)), float(np.percentile(az, 75))],
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--model", default="mug")
    ap.add_argument("--teacher", type=Path, default=None)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    import torch

    from useek.data.keypointnet import load_category
    from useek.evaluation import build_method, evaluate_method
    from useek.provenance import script_provenance
    from useek.training.teacher_metrics import best_channels, hit_rates

    torch.set_num_threads(args.threads)
    all_ids = tuple(range(11))
    test = list(load_category(args.data, "mug", split="test", semantic_ids=all_ids).shapes)
    student = build_method("useek", "mug", model=args.model)
    rows = {"student (SE(3))": _per_id(student, test, True)}
    if args.teacher is not None:
        rows["teacher (canonical)"] = _per_id(build_method("teacher", "mug", model=str(args.teacher)), test, False)
    handle = (8, 9, 10)
    val = list(load_category(args.data, "mug", split="val", semantic_ids=handle).shapes)
    test_h = list(load_category(args.data, "mug", split="test", semantic_ids=handle).shapes)
    from useek.evaluation.protocol import THRESHOLD_FACTOR

    val_kp = [student.detect(s.points) for s in val]
    kept = best_channels(hit_rates(val_kp, [s.keypoints_xyz for s in val], np.array([THRESHOLD_FACTOR * s.canonical_span() for s in val])), len(handle))

    class _Subset:
        name = "useek (handle channels)"

        def detect(self, points):
            return student.detect(points)[kept]

    handle_result = evaluate_method(_Subset(), test_h, "mug", "test", 0, True)
    six = evaluate_method(student, list(load_category(args.data, "mug", split="test").shapes), "mug", "test", 0, True)
    meta = script_provenance(sys.argv, Path(sys.executable).name)
    args.out.mkdir(parents=True, exist_ok=True)
    results = {**meta, "per_id": rows, "handle_channels": kept, "handle_miou": handle_result.miou, "handle_das": handle_result.das,
               "registry_ids_miou": six.miou, "n_test": len(test)}
    (args.out / "results.json").write_text(json.dumps(results, indent=1))
    from useek.data.categories import get_category

    names = get_category("mug").keypoint_names
    lines = [
        "# Mug: the rim's symmetry against the annotated diagonals",
        "",
        f"Command: `{meta['command']}`  ",
        f"Code version {meta['code_version']}; {len(test)} test mugs, seed 0. Recall: the nearest channel within 0.1 x span; "
        "distance in % of the span; azimuth: where the nearest channel sits about the body axis relative to the id, degrees "
        "(interquartile range; a cue-less channel spreads far).",
        "",
        "| id | " + " | ".join(f"{k}: recall % / median distance % / azimuth IQR" for k in rows) + " |",
        "|---|" + "---|" * len(rows),
    ]
    for i in all_ids:
        cells = [f"{100 * r[i]['recall']:.0f} / {100 * r[i]['median_distance']:.0f} / [{r[i]['azimuth_error_iqr'][0]:.0f}, {r[i]['azimuth_error_iqr'][1]:.0f}]" for r in rows.values()]
        lines.append(f"| {i} {names[i]} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Shipped student, SE(3): mIoU on the registry's ids (0, 2, 4, 6, 8, 10) {100 * six.miou:.1f}; on the handle ids (8, 9, 10) with "
        f"its 3 best channels on the validation split ({kept}): {100 * handle_result.miou:.1f} (DAS {100 * handle_result.das:.1f}).",
        "",
    ]
    (args.out / "table.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
