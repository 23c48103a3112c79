"""Which cameras should look at the held object: the task's four table-corner cameras, or four
cameras aimed at the object in the hand (as EDF re-observes the grasped object)? Both closed
loops, the hand cameras with a looser correction tolerance (2 cm / 0.1 rad instead of 5 mm /
0.03 rad), and the open loop, on the same episodes; one report written whole by one command.

Writes ``results.json`` (command, code and package versions, every row's summary) and
``table.md`` into ``--out``; per-row episode files under ``--out/<category>/<method>-<row>/``.

    python benchmarks/in_hand_cameras.py --data data/procedural --out docs/results/manipulation/in_hand_cameras
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

#: the rows: (name, closed loop, cameras, correction tolerance (m, rad) or None for the default)
ROWS = (
    ("open loop", False, "hand", None),
    ("task cameras", True, "task", None),
    ("hand cameras", True, "hand", None),
    ("hand cameras, 2 cm / 0.1 rad", True, "hand", (0.02, 0.1)),
)


def cameras_table(results: dict[str, Any]) -> str:
    """Markdown of the report's ``results.json``."""
    lines = [
        "# The closed loop's cameras: the task's corner cameras or cameras aimed at the held object",
        "",
        f"Command: `{results['command']}`  ",
        f"Code version {results['code_version']}; the first {results['episodes']} feasible episodes of each task (those of the main table), seed {results['seed']}.",
        "Executed place offset: the place executed after the looks against the exact one for the object's true pose in the hand",
        "(median, mm / rad).",
        "",
        "| category | method | " + " | ".join(f"{row[0]} overall" for row in ROWS) + " | " + " | ".join(f"{row[0]} executed place offset" for row in ROWS) + " |",
        "|---|---|" + "---|" * (2 * len(ROWS)),
    ]
    by_key: dict[tuple[str, str], dict[str, Any]] = {}
    for r in results["rows"]:
        by_key.setdefault((r["category"], r["method"]), {})[r["row"]] = r["summary"]
    for (category, method), rows in by_key.items():
        overall = [f"{rows[row[0]]['overall_success']:.2f}" if row[0] in rows else "-" for row in ROWS]
        offsets = []
        for n, *_ in ROWS:
            s = rows.get(n, {})
            m, rad = s.get("median_final_place_offset_m"), s.get("median_final_place_offset_rad")
            offsets.append("-" if m is None else f"{1000 * m:.1f} / {rad:.3f}")
        lines.append(f"| {category} | {method} | " + " | ".join(overall) + " | " + " | ".join(offsets) + " |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/procedural"))
    parser.add_argument("--out", type=Path, default=Path("docs/results/manipulation/in_hand_cameras"))
    parser.add_argument("--categories", default="airplane,guitar,knife,mug")
    parser.add_argument("--methods", default="oracle,useek")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)

    from useek.provenance import script_provenance
    from useek.sim.runner import plan_episodes, run_episodes, with_loop, with_method

    results: dict[str, Any] = {**script_provenance(sys.argv if argv is None else ["benchmarks/in_hand_cameras.py", *argv])}
    results.update(episodes=args.episodes, seed=args.seed, workers=args.workers, rows=[])
    start = time.perf_counter()
    for category in args.categories.split(","):
        base = plan_episodes(category, "oracle", args.data, args.episodes, args.seed)
        for method in args.methods.split(","):
            for name, closed, cameras, tolerance in ROWS:
                folder = args.out / category / f"{method}-{'-'.join(name.replace(',', '').replace('/', '').split())}"
                configs = with_loop(with_method(base, method), closed, cameras=cameras)
                if tolerance is not None:
                    configs = [replace(c, execution=replace(c.execution, closed_loop=replace(c.execution.closed_loop, tolerance_m=tolerance[0], tolerance_rad=tolerance[1]))) for c in configs]
                summary = run_episodes(configs, folder, args.workers)
                results["rows"].append({"category": category, "method": method, "row": name, "summary": summary})
    results["wall_s"] = time.perf_counter() - start
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "table.md").write_text(cameras_table(results))


if __name__ == "__main__":
    main()
