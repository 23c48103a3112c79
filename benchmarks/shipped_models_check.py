"""Do the shipped models' numbers reproduce? Every shipped student is evaluated again by the
command its ``metrics.json`` stands for (``useek evaluate --method useek --model NAME --data ROOT
--category CATEGORY --split test --seed 0``) on the data root given here, and the data's
fingerprint is compared with the training data's (``config.json``: the train and validation
clouds as labelled), which tells a changed model or evaluation from changed data.

Writes ``reproduction.json`` (the command, code and package versions, one row per model: recorded
and measured mIoU and DAS, their difference, whether the data is the training data) and
``reproduction.md`` from it into ``--out``.

    python benchmarks/shipped_models_check.py --procedural data/procedural --keypointnet ../shared/data/keypointnet \\
        --out docs/results/shipped_models
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
ZOO = ROOT / "src" / "useek" / "models_zoo"
#: a shipped number reproduces when the measured mIoU is within this of the recorded one (points)
TOLERANCE = 0.3


def training_data_fingerprint(data_root: Path, category: str, n_points: int = 2048) -> str:
    """The fingerprint the labels of a training run record for ``data_root``'s train and
    validation clouds (:func:`useek.training.labels.labels_data_fingerprint`)."""
    from useek.training.labels import labels_data_fingerprint

    return labels_data_fingerprint(data_root, category, n_points)


def check_model(name: str, data_root: Path, limit: int | None = None) -> dict[str, Any]:
    """Evaluate the shipped model ``name`` again on ``data_root`` (its recorded split and seed;
    ``limit``: the first shapes only) beside its recorded numbers and the data's fingerprint."""
    from useek.data.categories import resolve_category
    from useek.data.keypointnet import load_category
    from useek.evaluation import build_method, evaluate_method

    folder = ZOO / name
    config = json.loads((folder / "config.json").read_text())
    recorded = json.loads((folder / "metrics.json").read_text())
    cat = resolve_category(config["category"], data_root, None)  # as `useek evaluate` resolves it
    category = cat.name
    method = build_method("useek", category, model=name)
    shapes = list(load_category(data_root, category, split=recorded["split"], semantic_ids=cat.eval_semantic_ids).shapes)[:limit]
    measured = evaluate_method(method, shapes, category, split=recorded["split"], seed=recorded["seed"], transform=recorded.get("transformed", True))
    data_fp = training_data_fingerprint(data_root, category, int(config.get("n_points", 2048)))
    return {
        "model": name, "category": category, "data_root": str(data_root), "shapes": len(shapes),
        "recorded_miou": recorded["miou"], "measured_miou": measured.miou, "recorded_das": recorded["das"], "measured_das": measured.das,
        "difference_points": 100 * (measured.miou - recorded["miou"]),
        "training_data": data_fp == config["data"].get("data_fingerprint"), "data_fingerprint": data_fp, "training_fingerprint": config["data"].get("data_fingerprint"),
    }


def reproduction_table(results: dict[str, Any]) -> str:
    lines = [
        "# Shipped models: do their numbers reproduce?",
        "",
        f"Command: `{results['command']}`  ",
        f"Code version {results['code_version']}; packages: " + ", ".join(f"{k} {v}" for k, v in results.get("packages", {}).items()) + ".",
        f"A number reproduces when the measured mIoU is within {TOLERANCE} points of the recorded one. \"Training data\": the data root's train and",
        "validation clouds have the fingerprint the model's labels recorded (if not, the clouds differ from those it was trained and scored on).",
        "",
        "| model | shapes | recorded mIoU / DAS % | measured mIoU / DAS % | difference (points) | reproduces | training data |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results["rows"]:
        ok = abs(r["difference_points"]) <= TOLERANCE
        lines.append(
            f"| `{r['model']}` | {r['shapes']} | {100 * r['recorded_miou']:.1f} / {100 * r['recorded_das']:.1f} | {100 * r['measured_miou']:.1f} / {100 * r['measured_das']:.1f} | "
            f"{r['difference_points']:+.1f} | {'yes' if ok else 'no'} | {'yes' if r['training_data'] else 'no (' + r['data_fingerprint'] + ' against ' + str(r['training_fingerprint']) + ')'} |"
        )
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--procedural", type=Path, default=Path("data/procedural"))
    parser.add_argument("--keypointnet", type=Path, default=Path("../shared/data/keypointnet"))
    parser.add_argument("--models", default="airplane,bathtub,chair,guitar,knife,mug")
    parser.add_argument("--out", type=Path, default=Path("docs/results/shipped_models"))
    args = parser.parse_args(argv)

    from useek.data.categories import get_category
    from useek.provenance import script_provenance

    results: dict[str, Any] = {**script_provenance(sys.argv if argv is None else ["benchmarks/shipped_models_check.py", *argv]), "rows": []}
    for name in args.models.split(","):
        category = json.loads((ZOO / name / "config.json").read_text())["category"]
        root = args.procedural if get_category(category).procedural else args.keypointnet
        results["rows"].append(check_model(name, root))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "reproduction.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "reproduction.md").write_text(reproduction_table(results))


if __name__ == "__main__":
    main()
