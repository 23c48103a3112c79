"""The shipped students' table, read from ``src/useek/models_zoo/*/{config,metrics}.json``.

    python scripts/shipped_models_table.py [--out docs/results/shipped_models]

Writes ``results.json`` (the command, the code version and one row per model) and ``table.md``
from it. The README's "Shipped students" block is copied from ``table.md``
(``scripts/readme_tables.py``), and a test renders the zoo again and compares, so a re-shipped
model with a stale table fails the tests.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
ZOO = ROOT / "src" / "useek" / "models_zoo"


def model_rows(zoo: Path = ZOO) -> list[dict[str, Any]]:
    """One row per shipped model: its data, loss, training clouds, channels and test metrics."""
    from useek.data.categories import get_category

    rows = []
    for folder in sorted(p for p in zoo.iterdir() if (p / "config.json").is_file()):
        config = json.loads((folder / "config.json").read_text())
        metrics = json.loads((folder / "metrics.json").read_text())
        views = config.get("views")
        rows.append(
            {
                "model": folder.name,
                "data": "procedural" if get_category(config["category"]).procedural else "real KeypointNet",
                "loss": config["loss"],
                "views": None if not views else {"views": views["views"], "kinds": views["kinds"]},
                "channels": len(config["channels"]),
                "n_train": config["data"].get("n_train"),
                "split": metrics["split"],
                "n_test": metrics["n_shapes"],
                "miou": metrics["miou"],
                "das": metrics["das"],
            }
        )
    return rows


def table_markdown(results: dict[str, Any]) -> str:
    lines = [
        "# Shipped students",
        "",
        f"Command: `{results['command']}`  ",
        "Read from each model's `config.json` and `metrics.json` (its test split under seeded random SE(3), seed 0).",
        "",
        "| model | data | loss | training clouds | training shapes | channels | test shapes | mIoU / DAS % |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results["rows"]:
        clouds = "complete" if r["views"] is None else f"complete + {r['views']['views']} partial views ({', '.join(r['views']['kinds'])})"
        lines.append(
            f"| `{r['model']}` | {r['data']} | {r['loss']} | {clouds} | {r['n_train']} | {r['channels']} | {r['n_test']} | "
            f"{100 * r['miou']:.1f} / {100 * r['das']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "shipped_models")
    args = parser.parse_args()
    from useek.io import atomic_write_json, atomic_write_text
    from useek.provenance import portable_command, provenance

    results = {"command": portable_command(["python", *sys.argv]), **provenance(), "rows": model_rows()}
    atomic_write_json(args.out / "results.json", results)
    atomic_write_text(args.out / "table.md", table_markdown(results))
    print(table_markdown(results))


if __name__ == "__main__":
    main()
