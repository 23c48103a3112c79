"""Teacher report: the teacher's rows of the keypoint benchmark, categories it lacks, and the
previous report's numbers beside the new ones (not part of the tests).

    .venv/bin/python benchmarks/teacher_report.py --keypoints docs/results/keypoints/results.json \\
        --run mug=../runs/teacher_diag/mug/k6_s0_e15 --procedural data/procedural \\
        --previous docs/results/teacher/previous/results.json --out docs/results/teacher

* Categories of ``--keypoints`` (a ``useek benchmark keypoints`` report) are read from it: its
  "teacher on canonical clouds", "Skeleton Merger" (the teacher under seeded SE(3)) and ISS rows,
  the kept channels, the teacher seeds and the one kept, and the teachers' training time.
* ``--run CATEGORY=RUN`` evaluates a teacher run (or a pipeline folder: its kept seed) that the
  keypoint report lacks, with the same three rows, seed and transforms (the channels are chosen on
  the validation split as the pipeline does).
* ``--previous`` is an earlier report of this script; its canonical and SE(3) numbers stand in
  their own columns. Nothing is typed by hand.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from useek.io import atomic_write_json, atomic_write_text, category_path, read_json, unique_pairs
from useek.provenance import code_version, portable_command, portable_path

#: this report's rows -> the keypoint report's rows they are read from
ROWS = {"teacher_canonical": "teacher_canonical", "skeleton_merger_se3": "skeleton_merger", "iss_se3": "iss"}
PAPER = {  # the paper's teacher-on-canonical, Skeleton Merger SE(3) and ISS mIoU (%)
    "airplane": (87.0, 19.9, 31.9),
    "chair": (65.3, 10.7, 9.9),
    "guitar": (71.1, 24.2, 34.6),
    "knife": (40.3, 18.8, 35.8),
}


def _metrics(m: dict[str, Any]) -> dict[str, float]:
    return {"miou": m["miou"], "das": m["das"], "ms_per_cloud": 1000 * m["seconds_per_cloud"]}


def _seeds(selection: dict[str, Any] | None) -> dict[str, Any] | None:
    if selection is None:
        return None
    return {"kept": selection["chosen"], "val_miou_kept": {c["run"]: c.get("val_miou_kept") for c in selection["candidates"]}}


def rows_from_keypoint_report(report: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per category of a keypoint benchmark report, from its teacher, Skeleton Merger and
    ISS rows (no evaluation)."""
    from useek.data.categories import get_category

    rows = []
    for category, entry in report["categories"].items():
        k = get_category(category).teacher_keypoints
        stages = entry.get("stage_seconds", {})
        seconds = next((v for key, v in stages.items() if key.startswith("teacher, all")), stages.get("teacher (recorded training)", 0.0))
        row = {
            "category": category,
            "data": entry["data"],
            "n_test": entry["n_test"],
            "K": k,
            "channels": entry["channels"] if entry["channels"] is not None else list(range(k)),
            "seeds": _seeds(entry.get("teacher_selection")),
            "train_minutes": seconds / 60,
            "source": "keypoint report",
        }
        for name, key in ROWS.items():
            row[name] = _metrics(entry["rows"][key])
        rows.append(row)
    return rows


def evaluate_run(category: str, run: Path, data: Path, kind: str, seed: int, out: Path) -> dict[str, Any]:
    """The three rows for a teacher ``run`` (or a pipeline folder's kept seed) on ``data``'s test split."""
    from useek.benchmark.keypoints import recorded_training_seconds
    from useek.data.categories import get_category
    from useek.data.keypointnet import load_category
    from useek.evaluation import build_method, evaluate_method
    from useek.training.channels import select_channels
    from useek.training.teacher_selection import SELECTION_FILE, chosen_teacher_run, teacher_seed_runs

    pipeline = (run / SELECTION_FILE).is_file() or (run / "teacher").is_dir()
    teacher = chosen_teacher_run(run) if pipeline else run
    k = read_json(teacher / "config.json")["num_keypoints"]
    keep = get_category(category).student_keypoints
    channels = select_channels(teacher, data, keep) if keep and keep < k else list(range(k))
    shapes = list(load_category(data, category, split="test").shapes)
    seeds = teacher_seed_runs(run) if pipeline else [run]
    row: dict[str, Any] = {
        "category": category,
        "data": kind,
        "n_test": len(shapes),
        "K": k,
        "channels": channels,
        "seeds": _seeds(read_json(run / SELECTION_FILE)) if (run / SELECTION_FILE).is_file() else None,
        "train_minutes": sum(recorded_training_seconds(r) for r in seeds) / 60,
        "source": portable_path(run),
    }
    for name, method, options, transform in (
        ("teacher_canonical", "teacher", {"model": str(teacher), "channels": channels}, False),
        ("skeleton_merger_se3", "teacher", {"model": str(teacher), "channels": channels}, True),
        ("iss_se3", "iss", {"k": len(channels)}, True),
    ):
        res = evaluate_method(build_method(method, category, **options), shapes, category, "test", seed, transform)
        res.save(out / "evaluated" / category / name)
        row[name] = _metrics(res.metrics())
    return row


def table_markdown(results: dict[str, Any], previous: dict[str, Any] | None) -> str:
    """The report's ``table.md``."""
    old = {r["category"]: r for r in (previous or {}).get("rows", [])}
    pct = lambda m: f"{100 * m['miou']:.1f} / {100 * m['das']:.1f}"  # noqa: E731
    lines = [
        "# Teacher: mIoU / DAS (%) on canonical test clouds and under random SE(3)",
        "",
        f"Command: `{results['command']}`  ",
        f"Code version {results['code_version']}, seed {results['seed']}, threshold 0.1 x the longest canonical span. "
        "*previous* is the report this one replaces "
        f"(`{results['previous']}`, one teacher seed per category). Rows marked *keypoint report* are read "
        f"from `{results['keypoints']}`; the others were evaluated by this command. Procedural categories "
        "are this project's shapes, not ShapeNet.",
        "",
        "| category | data | test shapes | K kept | teacher seed kept (val mIoU of each seed) | teacher canonical: previous | new | "
        "teacher SE(3): previous | new | ISS SE(3) | paper: canonical / SE(3) / ISS | teacher training min (all seeds) | source |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results["rows"]:
        c, was = r["category"], old.get(r["category"])
        seeds = "-" if r["seeds"] is None else f"{r['seeds']['kept']} (" + ", ".join(
            "-" if v is None else f"{100 * v:.0f}" for v in r["seeds"]["val_miou_kept"].values()) + ")"
        paper = " / ".join(f"{v}" for v in PAPER[c]) if c in PAPER else "-"
        lines.append(
            f"| {c} | {r['data']} | {r['n_test']} | {len(r['channels'])} of {r['K']} | {seeds} | "
            f"{'-' if was is None else pct(was['teacher_canonical'])} | {pct(r['teacher_canonical'])} | "
            f"{'-' if was is None else pct(was['skeleton_merger_se3'])} | {pct(r['skeleton_merger_se3'])} | "
            f"{pct(r['iss_se3'])} | {paper} | {r['train_minutes']:.1f} | {r['source']} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keypoints", type=Path, required=True, help="a useek benchmark keypoints results.json")
    ap.add_argument("--run", action="append", default=[], type=category_path, help="CATEGORY=RUN: a teacher or pipeline run to evaluate here")
    ap.add_argument("--procedural", type=Path, default=Path("data/procedural"))
    ap.add_argument("--real", type=Path, default=None, help="KeypointNet root, for --run categories with real clouds")
    ap.add_argument("--previous", type=Path, default=None, help="an earlier results.json of this script")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    try:
        runs = unique_pairs(args.run, "--run")
    except ValueError as exc:
        ap.error(str(exc))
    import torch

    from useek.data.categories import get_category

    torch.set_num_threads(args.threads)
    version = code_version()  # before the evaluations below write their metrics under --out
    rows = rows_from_keypoint_report(read_json(args.keypoints))
    for category, run in runs.items():
        procedural = get_category(category).procedural
        data = args.procedural if procedural else args.real
        if data is None:
            raise SystemExit(f"--run {category}: a category with real clouds needs --real")
        rows.append(evaluate_run(category, run, data, "procedural" if procedural else "real", args.seed, args.out))
    previous = read_json(args.previous) if args.previous is not None else None
    results = {
        "command": portable_command(["python", *sys.argv]),
        "code_version": version,
        "seed": args.seed,
        "keypoints": portable_path(args.keypoints),
        "previous": None if args.previous is None else portable_path(args.previous),
        "rows": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out / "results.json", results)
    text = table_markdown(results, previous)
    atomic_write_text(args.out / "table.md", text)
    print(text)


if __name__ == "__main__":
    main()
