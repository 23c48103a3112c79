"""How far each method's transferred grasps lie from the instances' ground-truth grasps, split by
what became of the pick: read from the ``episodes.jsonl`` files of ``useek sim benchmark`` reports.

    python benchmarks/pick_offsets.py docs/results/ndf/simulator_100_knife_seed0 [REPORT ...] \\
        --out docs/results/ndf/pick_offsets_knife_seeds.md

For every category and method folder of each report: the episodes whose pick was grasped, failed
on IK for every candidate, or ended otherwise (grasp lost, planning, no frame), with the median
offset (mm / rad, the smaller over the gripper's half turn) and how many were turned by more than
pi/2 (a grasp from the wrong side: the transferred frame flipped, not an execution loss); and, for
the episodes that got a place pose, the median offset of the commanded place from the exact one
(recorded by reports from code e7ba5ee on).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from useek.io import print_or_write
from useek.provenance import portable_command

#: An offset beyond this angle (rad) is a grasp from the wrong side.
FLIPPED = np.pi / 2


def outcome(record: dict) -> str:
    """``"grasped"``, ``"ik"`` (no candidate reached) or ``"other"``."""
    if record["grasp_success"]:
        return "grasped"
    return "ik" if (record.get("failure") or "").startswith("ik (") and "(place)" not in record["failure"] else "other"


def offset_rows(report: Path) -> list[dict]:
    """One row per category, method and outcome of a report folder."""
    rows = []
    for episodes in sorted(report.glob("*/*/episodes.jsonl")):
        category, method = episodes.parent.parent.name, episodes.parent.name
        records = [json.loads(line) for line in episodes.read_text().splitlines() if line.strip()]
        if not any(r.get("pick_offset_rad") is not None for r in records):
            raise ValueError(f"{episodes}: no episode has a pick offset (a report older than code a3feea2?)")
        for kind in ("grasped", "ik", "other"):
            chosen = [r for r in records if outcome(r) == kind and r.get("pick_offset_rad") is not None]
            if not chosen:
                continue
            metres = np.array([r["pick_offset_m"] for r in chosen])
            radians = np.array([r["pick_offset_rad"] for r in chosen])
            places = [r for r in chosen if r.get("place_offset_rad") is not None]
            rows.append({"report": report.name, "category": category, "method": method, "outcome": kind, "episodes": len(chosen),
                         "median_mm": float(1000 * np.median(metres)), "median_rad": float(np.median(radians)), "flipped": int((radians > FLIPPED).sum()),
                         "places": len(places),
                         "place_mm": float(1000 * np.median([r["place_offset_m"] for r in places])) if places else None,
                         "place_rad": float(np.median([r["place_offset_rad"] for r in places])) if places else None})
    if not rows:
        raise ValueError(f"{report}: no <category>/<method>/episodes.jsonl inside")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reports", nargs="+", type=Path, help="useek sim benchmark output folders")
    parser.add_argument("--out", type=Path, help="markdown file (default: print)")
    args = parser.parse_args()
    lines = [
        "# Pick and place offsets: transferred grasp against the ground-truth grasp, by outcome", "",
        f"Command: `{portable_command(['python', *sys.argv])}`", "",
        "Flipped: offset above pi/2 rad (a grasp from the wrong side).", "",
        "| report | category | method | outcome | episodes | median pick offset (mm / rad) | flipped | place poses | median place offset (mm / rad) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for report in args.reports:
        for r in offset_rows(report):
            place = "-" if r["place_mm"] is None else f"{r['place_mm']:.1f} / {r['place_rad']:.3f}"
            lines.append(f"| {r['report']} | {r['category']} | {r['method']} | {r['outcome']} | {r['episodes']} | {r['median_mm']:.1f} / {r['median_rad']:.3f} | {r['flipped']} | {r['places']} | {place} |")
    text = "\n".join(lines) + "\n"
    print_or_write(text, args.out)


if __name__ == "__main__":
    main()
