"""Shipped students before and after retraining on the new teachers, in one run (not a test).

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/retrained_models.py --old-commit 3e3480f \\
        --data airplane=data/procedural --data bathtub=../shared/data/keypointnet \\
        --real-airplanes ../shared/data/keypointnet --out docs/results/teacher/retrained

For every ``--data CATEGORY=ROOT``: the old student (``useek/models_zoo/<category>`` as committed
at ``--old-commit``, read from git into a temporary folder) and the new one
(``useek/models_zoo/<category>``) on the same test split, under the same seeded random SE(3)
transforms (seed 0); and the teacher on canonical clouds. Its old number is read from the teacher
report as committed at ``--old-commit`` (``docs/results/teacher/results.json``; the old runs are
gone), the new one is measured on ``--teachers CATEGORY=RUN`` with the channels kept in
``RUN/../channels.json``. ``--real-airplanes`` adds the real KeypointNet airplanes (every cloud
there with all evaluated ids annotated) with both procedural-airplane models.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from useek.io import category_path, unique_pairs

REPO = Path(__file__).resolve().parents[1]


def _evaluate(method: str, category: str, shapes: list, transform: bool, **options) -> dict:
    from useek.evaluation import build_method, evaluate_method

    r = evaluate_method(build_method(method, category, **options), shapes, category, "test", 0, transform)
    return {"miou": r.miou, "das": r.das, "n": len(shapes)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old-commit", required=True, help="the commit whose shipped models are the 'old' ones")
    ap.add_argument("--data", action="append", required=True, type=category_path, help="CATEGORY=ROOT, repeated")
    ap.add_argument("--teachers", action="append", default=[], type=category_path, help="CATEGORY=TEACHER_RUN (with its kept channels in RUN/../channels.json)")
    ap.add_argument("--real-airplanes", type=Path, default=None)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    try:
        data = unique_pairs(args.data, "--data")
        teachers = unique_pairs(args.teachers, "--teachers")
    except ValueError as exc:
        ap.error(str(exc))

    import torch

    from useek.data.keypointnet import load_category
    from useek.provenance import committed_file, script_provenance

    torch.set_num_threads(args.threads)
    import tempfile

    old_root = Path(tempfile.mkdtemp(prefix="old_zoo_"))
    for category in data:
        (old_root / category).mkdir()
        for name in ("config.json", "model.safetensors"):
            (old_root / category / name).write_bytes(committed_file(args.old_commit, f"src/useek/models_zoo/{category}/{name}"))
    args.old = old_root
    # the teacher report as committed with the old models: today's report holds the new teachers
    old_report = json.loads(committed_file(args.old_commit, "docs/results/teacher/results.json"))
    old_teacher = {r["category"]: r["teacher_canonical"]["miou"] for r in old_report["rows"]}
    zoo = REPO / "src" / "useek" / "models_zoo"
    rows = []
    for category, root in data.items():
        shapes = list(load_category(root, category, split="test").shapes)
        row = {"category": category, "data": str(root), "old_teacher_canonical": old_teacher.get(category)}
        row["old_useek"] = _evaluate("useek", category, shapes, True, model=str(args.old / category))
        row["new_useek"] = _evaluate("useek", category, shapes, True, model=str(zoo / category))
        if category in teachers:
            run = Path(teachers[category])
            channels = json.loads((run.parent / "channels.json").read_text())["channels"]
            row["new_teacher_canonical"] = _evaluate("teacher", category, shapes, False, model=str(run), channels=channels)["miou"]
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.real_airplanes is not None:
        shapes = list(load_category(args.real_airplanes, "airplane", split="all").shapes)
        row = {"category": "airplane (real, all clouds)", "data": str(args.real_airplanes), "old_teacher_canonical": None}
        row["old_useek"] = _evaluate("useek", "airplane", shapes, True, model=str(args.old / "airplane"))
        row["new_useek"] = _evaluate("useek", "airplane", shapes, True, model=str(zoo / "airplane"))
        rows.append(row)
        print(json.dumps(row), flush=True)
    meta = script_provenance(sys.argv, Path(sys.executable).name)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps({**meta, "rows": rows}, indent=1))

    def pct(v):
        return "-" if v is None else f"{100 * v:.1f}"

    lines = [
        "# Shipped students before and after the teacher work",
        "",
        f"Command: `{meta['command']}`  ",
        f"Code version {meta['code_version']}. USEEK: the shipped student under seeded random SE(3) (seed 0), mIoU / DAS %, old and new on the "
        "same shapes in this run. Teacher canonical: old from the teacher report committed with the old models (its runs are gone), new measured here.",
        "",
        "| category | test shapes | teacher canonical: old | new | USEEK SE(3): old | new |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        o, n = r["old_useek"], r["new_useek"]
        lines.append(
            f"| {r['category']} | {n['n']} | {pct(r['old_teacher_canonical'])} | {pct(r.get('new_teacher_canonical'))} | "
            f"{pct(o['miou'])} / {pct(o['das'])} | {pct(n['miou'])} / {pct(n['das'])} |"
        )
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
