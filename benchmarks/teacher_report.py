"""Teacher rows of the keypoint table, with ISS from the same run (not part of the tests).

    .venv/bin/python benchmarks/teacher_report.py --runs RUNS_DIR --procedural DATA --real ../shared/data/keypointnet \
        --out docs/results/teacher

For every ``RUNS_DIR/teacher_<category>`` run: the channels the student would keep are chosen on
the validation split (:func:`useek.training.channels.select_channels`), then the teacher is
evaluated on the canonical test clouds ("teacher on canonical clouds") and under seeded random
SE(3) ("Skeleton Merger" row), and ISS with the same number of keypoints under the same
transforms. Writes ``table.md`` and ``results.json`` with the training wall time from the run's log.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

from useek.data.categories import get_category
from useek.data.keypointnet import load_category
from useek.evaluation import build_method, evaluate_method
from useek.training.channels import select_channels

PAPER_TEACHER_CANONICAL = {"airplane": 87.0, "chair": 65.3, "guitar": 71.1, "knife": 40.3}
PAPER_SKELETON_MERGER_SE3 = {"airplane": 19.9, "chair": 10.7, "guitar": 24.2, "knife": 18.8}
PAPER_ISS = {"airplane": 31.9, "chair": 9.9, "guitar": 34.6, "knife": 35.8}


def training_seconds(run: Path) -> float:
    with (run / "log.csv").open() as fh:
        return sum(float(r["seconds"]) for r in csv.DictReader(fh))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=Path, required=True)
    ap.add_argument("--procedural", type=Path, required=True)
    ap.add_argument("--real", type=Path, default=None)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rows = []
    for run in sorted(args.runs.glob("teacher_*")):
        if not (run / "model.safetensors").is_file():
            continue
        category = run.name.removeprefix("teacher_")
        cat = get_category(category)
        data = args.procedural if cat.procedural else args.real
        if data is None:
            continue
        k = json.loads((run / "config.json").read_text())["num_keypoints"]
        keep = cat.student_keypoints
        channels = select_channels(run, data, keep) if keep and keep < k else list(range(k))
        shapes = list(load_category(data, category, split="test").shapes)
        row = {"category": category, "data": "real" if not cat.procedural else "procedural", "n_test": len(shapes),
               "K": k, "channels": channels, "train_minutes": training_seconds(run) / 60}
        for name, method, options, transform in (
            ("teacher_canonical", "teacher", {"model": str(run), "channels": channels}, False),
            ("skeleton_merger_se3", "teacher", {"model": str(run), "channels": channels}, True),
            ("iss_se3", "iss", {"k": len(channels)}, True),
        ):
            t0 = time.perf_counter()
            res = evaluate_method(build_method(method, category, **options), shapes, category, "test", args.seed, transform)
            row[name] = {"miou": res.miou, "das": res.das, "ms_per_cloud": 1000 * res.seconds_per_cloud,
                         "seconds": time.perf_counter() - t0}
            res.save(args.out / category / name)
        rows.append(row)
        print(f"{category:9s} canonical {100 * row['teacher_canonical']['miou']:5.1f}  SE(3) {100 * row['skeleton_merger_se3']['miou']:5.1f}"
              f"  ISS {100 * row['iss_se3']['miou']:5.1f}  train {row['train_minutes']:.1f} min")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps({"seed": args.seed, "rows": rows}, indent=2) + "\n")
    lines = [
        "| category | data | test shapes | K kept | teacher canonical mIoU / DAS | teacher SE(3) mIoU / DAS | ISS SE(3) mIoU / DAS | paper: canonical / SE(3) / ISS | train min |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        c = r["category"]
        paper = f"{PAPER_TEACHER_CANONICAL[c]} / {PAPER_SKELETON_MERGER_SE3[c]} / {PAPER_ISS[c]}" if c in PAPER_ISS else "-"
        cell = lambda k: f"{100 * r[k]['miou']:.1f} / {100 * r[k]['das']:.1f}"  # noqa: E731
        lines.append(f"| {c} | {r['data']} | {r['n_test']} | {len(r['channels'])} of {r['K']} | {cell('teacher_canonical')} | "
                     f"{cell('skeleton_merger_se3')} | {cell('iss_se3')} | {paper} | {r['train_minutes']:.1f} |")
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
