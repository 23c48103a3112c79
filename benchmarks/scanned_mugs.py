"""The mug task on real scanned mugs and cups: one report, written whole by one command.

For every scale and method, ``--episodes`` episodes of ``useek sim evaluate --scanned`` (the
scanned objects are the instances, as ``useek.sim.runner.plan_episodes`` assigns them; the demo
is the procedural demo mug), then
``results.json`` (the command, code and package versions, every row's summary and its
placed-on-target count per scanned object) and ``table.md`` from it, into ``--out``. Per-row
episode files go under ``--out/scale_<S>/<method>/``.

    python benchmarks/scanned_mugs.py --scanned ../shared/data/scanned_objects --data data/procedural \\
        --out docs/results/manipulation/scanned
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any


def per_object(records: list[dict[str, Any]]) -> dict[str, list[int]]:
    """Scanned object -> [placed on target, episodes], in first-seen order."""
    placed: Counter[str] = Counter()
    seen: Counter[str] = Counter()
    for r in records:
        seen[r["instance"]] += 1
        placed[r["instance"]] += bool(r["overall_success"])
    return {name: [placed[name], seen[name]] for name in seen}


def scanned_table(results: dict[str, Any]) -> str:
    """Markdown of the report's ``results.json`` contents (one row per scale and method)."""
    objects = sorted({name for row in results["rows"] for name in row["objects"]})
    lines = [
        "# Real scanned mugs and cups: the mug task on shapes never generated",
        "",
        f"Command: `{results['command']}`  ",
        f"Code version {results['code_version']}; {results['episodes']} episodes per row, seed {results['seed']}; "
        "scanned objects as the instances, the procedural demo mug as the demo.",
        "",
        "| scale | method | grasp | overall | " + " | ".join(objects) + " | failures |",
        "|---" * (5 + len(objects)) + "|",
    ]
    for row in results["rows"]:
        s = row["summary"]
        cells = [f"{row['objects'][o][0]}/{row['objects'][o][1]}" if o in row["objects"] else "-" for o in objects]
        fails = ", ".join(f"{k} {v}" for k, v in s["failures"].items() if k != "none")
        lines.append(f"| {row['scale']} | {row['method']} | {s['grasp_success']:.2f} | {s['overall_success']:.2f} | " + " | ".join(cells) + f" | {fails} |")
    lines += ["", "Per-object cells: placed on target / episodes.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scanned", type=Path, required=True, help="folder of the scanned objects")
    parser.add_argument("--data", type=Path, default=Path("data/procedural"), help="procedural meshes (the demo mug)")
    parser.add_argument("--out", type=Path, default=Path("docs/results/manipulation/scanned"))
    parser.add_argument("--methods", default="oracle,useek,useek-fit,icp")
    parser.add_argument("--scales", default="1.0,0.8")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)

    from useek.provenance import script_provenance
    from useek.sim.runner import plan_episodes, run_episodes

    results: dict[str, Any] = {**script_provenance(sys.argv if argv is None else ["benchmarks/scanned_mugs.py", *argv])}
    results.update(episodes=args.episodes, seed=args.seed, workers=args.workers, rows=[])
    start = time.perf_counter()
    for scale in (float(s) for s in args.scales.split(",")):
        for method in args.methods.split(","):
            configs = plan_episodes("mug", method, args.data, args.episodes, args.seed, scanned_root=args.scanned, scanned_scale=scale)
            folder = args.out / f"scale_{scale}" / method
            summary = run_episodes(configs, folder, args.workers)
            records = [json.loads(line) for line in (folder / "episodes.jsonl").read_text().splitlines()]
            results["rows"].append({"scale": scale, "method": method, "summary": summary, "objects": per_object(records)})
    results["wall_s"] = time.perf_counter() - start
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "table.md").write_text(scanned_table(results))


if __name__ == "__main__":
    main()
