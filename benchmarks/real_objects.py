"""Pick and place on real meshes: the airplane, knife and mug tasks on the 18 declared objects of
``../shared/data/real_objects`` (``useek/sim/real_objects.yaml``), one report written whole by one
command.

Every object gets ``--episodes`` episodes of its own (no spare instance takes an infeasible one's
place: an object with no executable ground-truth grasp in 15 pose draws counts as infeasible
there); the demo is each task's procedural demo object, and USEEK is the procedurally trained
shipped student. Each method runs open and closed loop on the same episodes. Writes
``results.json`` (command, code and package versions, every row's summary, per-object counts)
and ``table.md`` from it into ``--out``; per-row episode files under ``--out/<category>/<row>/``.

    python benchmarks/real_objects.py --root ../shared/data/real_objects --data data/procedural \\
        --out docs/results/manipulation/real_objects
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

CATEGORIES = ("airplane", "knife", "mug")


def per_object(records: list[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Object -> {"episodes", "feasible", "grasped", "placed"}."""
    out: dict[str, Counter] = {}
    for r in records:
        c = out.setdefault(r["instance"], Counter())
        c["episodes"] += 1
        c["feasible"] += not (r["failure"] or "").startswith("infeasible")
        c["grasped"] += bool(r["grasp_success"])
        c["placed"] += bool(r["overall_success"])
    return {name: dict(c) for name, c in out.items()}


def pooled(objects: dict[str, dict[str, int]]) -> dict[str, float]:
    """Grasp and overall success over the feasible episodes of all objects."""
    feasible = sum(o.get("feasible", 0) for o in objects.values())
    return {
        "feasible": feasible,
        "grasp": sum(o.get("grasped", 0) for o in objects.values()) / feasible if feasible else 0.0,
        "overall": sum(o.get("placed", 0) for o in objects.values()) / feasible if feasible else 0.0,
    }


def real_objects_table(results: dict[str, Any]) -> str:
    """Markdown of the report's ``results.json``: one line per category and row (pooled over
    the feasible episodes), then per object."""
    lines = [
        "# Pick and place on real meshes",
        "",
        f"Command: `{results['command']}`  ",
        f"Code version {results['code_version']}; {results['episodes']} episodes per object, seed {results['seed']}; the declared real objects",
        "(`useek/sim/real_objects.yaml`) as the instances, each task's procedural demo object as the demo, the procedurally trained",
        "students. Success rates pool the feasible episodes (the ground-truth grasp executable at the drawn pose).",
        "",
        "| category | row | feasible episodes | grasp | overall | failures |",
        "|---|---|---|---|---|---|",
    ]
    for row in results["rows"]:
        p = row["pooled"]
        fails = ", ".join(f"{k} {v}" for k, v in row["summary"]["failures"].items() if k not in ("none", "infeasible"))
        lines.append(f"| {row['category']} | {row['row']} | {p['feasible']} | {p['grasp']:.2f} | {p['overall']:.2f} | {fails} |")
    lines += ["", "Per object: placed / feasible episodes (grasped in brackets).", ""]
    for category in CATEGORIES:
        rows = [r for r in results["rows"] if r["category"] == category]
        if not rows:
            continue
        names = sorted({n for r in rows for n in r["objects"]})
        lines += [f"**{category}**", "", "| row | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
        for r in rows:
            cells = [f"{o['placed']}/{o['feasible']} ({o['grasped']})" if (o := r["objects"].get(n)) else "-" for n in names]
            lines.append(f"| {r['row']} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, required=True, help="the folder of the real objects (../shared/data/real_objects)")
    parser.add_argument("--data", type=Path, default=Path("data/procedural"), help="procedural meshes (the demo objects)")
    parser.add_argument("--out", type=Path, default=Path("docs/results/manipulation/real_objects"))
    parser.add_argument("--categories", default=",".join(CATEGORIES))
    parser.add_argument("--methods", default="oracle,useek")
    parser.add_argument("--loops", default="closed,open", help="closed and/or open, each a row per method")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per object")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)

    from useek.provenance import script_provenance
    from useek.sim.runner import plan_episodes, run_episodes, with_loop, with_method
    from useek.sim.scanned import REAL_OBJECTS_FILE, declared_objects

    results: dict[str, Any] = {**script_provenance(sys.argv if argv is None else ["benchmarks/real_objects.py", *argv])}
    results.update(episodes=args.episodes, seed=args.seed, workers=args.workers, rows=[])
    start = time.perf_counter()
    for category in args.categories.split(","):
        count = len(declared_objects(REAL_OBJECTS_FILE, args.root, category))
        base = plan_episodes(category, "oracle", args.data, args.episodes * count, args.seed, scanned_root=args.root, objects_file=REAL_OBJECTS_FILE)
        base = [replace(c, spare_models=()) for c in base]
        for method in args.methods.split(","):
            for loop in args.loops.split(","):
                name = method if loop == "closed" else f"{method} (open loop)"
                folder = args.out / category / (method if loop == "closed" else f"{method}-open-loop")
                summary = run_episodes(with_loop(with_method(base, method), loop == "closed"), folder, args.workers)
                records = [json.loads(line) for line in (folder / "episodes.jsonl").read_text().splitlines()]
                objects = per_object(records)
                results["rows"].append({"category": category, "row": name, "summary": summary, "objects": objects, "pooled": pooled(objects)})
    results["wall_s"] = time.perf_counter() - start
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "table.md").write_text(real_objects_table(results))


if __name__ == "__main__":
    main()
