"""Two committed reports of one kind side by side, with their difference (nothing typed by hand).

Reads two ``results.json`` files written by the same command (at two code versions, or with two
models) and writes a markdown table with the numbers of both:

    python benchmarks/compare_reports.py manipulation docs/results/manipulation/previous/results.json \\
        docs/results/manipulation/results.json --names previous,new --out docs/results/manipulation/comparison.md
    python benchmarks/compare_reports.py keypoints docs/results/keypoints/previous/results.json \\
        docs/results/keypoints/results.json --names previous,new --out docs/results/keypoints/comparison.md

``manipulation`` compares ``useek sim benchmark`` reports (grasp and overall success per task and
method); ``keypoints`` compares ``useek benchmark keypoints`` reports (mIoU and DAS per category and
row under the same seeded transforms, and the real-airplane transfer).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

from useek.provenance import portable_command


def _header(title: str, before: dict, after: dict, before_name: str, after_name: str, describe: Callable[[dict], str]) -> list[str]:
    return [
        f"# {title}: {before_name} against {after_name}",
        "",
        f"Command: `{portable_command(['python', *sys.argv])}`",
        "",
        f"- {before_name}: `{before.get('command', '?')}` ({describe(before)}, code {before.get('code_version', 'unknown')})",
        f"- {after_name}: `{after.get('command', '?')}` ({describe(after)}, code {after.get('code_version', 'unknown')})",
        "",
    ]


def _change(old: float | None, new: float, scale: float, digits: int) -> tuple[str, str]:
    """``(old cell, change cell)``: '-' for both when the row is new."""
    if old is None:
        return "-", "-"
    return f"{old * scale:.{digits}f}", f"{(new - old) * scale:+.{digits}f}"


def manipulation_table(before: dict, after: dict, before_name: str, after_name: str) -> str:
    """Grasp and overall success of every (task, method) of ``after``, beside ``before``'s."""
    lines = _header(
        "Manipulation", before, after, before_name, after_name,
        lambda r: f"{r.get('episodes')} {r.get('episodes_kind', 'all poses')} episodes",
    )
    lines += [
        f"| task | method | grasp {before_name} | grasp {after_name} | overall {before_name} | overall {after_name} | overall change |",
        "|---|---|---|---|---|---|---|",
    ]
    for category, methods in after["categories"].items():
        for method, s in methods.items():
            old = before.get("categories", {}).get(category, {}).get(method)
            og, _ = _change(None if old is None else old["grasp_success"], s["grasp_success"], 1, 2)
            oo, delta = _change(None if old is None else old["overall_success"], s["overall_success"], 1, 2)
            lines.append(f"| {category} | {method} | {og} | {s['grasp_success']:.2f} | {oo} | {s['overall_success']:.2f} | {delta} |")
    return "\n".join(lines) + "\n"


def _keypoint_rows(title: str, labels: dict, old_rows: dict, new_rows: dict, before_name: str, after_name: str) -> list[str]:
    lines = [
        title,
        "",
        f"| method | mIoU {before_name} | mIoU {after_name} | mIoU change | DAS {before_name} | DAS {after_name} |",
        "|---|---|---|---|---|---|",
    ]
    for key, new in new_rows.items():
        old = old_rows.get(key)
        om, delta = _change(None if old is None else old["miou"], new["miou"], 100, 1)
        od, _ = _change(None if old is None else old["das"], new["das"], 100, 1)
        lines.append(f"| {labels.get(key, key)} | {om} | {100 * new['miou']:.1f} | {delta} | {od} | {100 * new['das']:.1f} |")
    return [*lines, ""]


def keypoints_table(before: dict, after: dict, before_name: str, after_name: str) -> str:
    """mIoU / DAS (%) of every (category, row) of ``after`` beside ``before``'s, and the
    real-airplane transfer when both have it."""
    labels = {**before.get("row_labels", {}), **after.get("row_labels", {})}
    lines = _header(
        "Keypoint benchmark", before, after, before_name, after_name,
        lambda r: f"categories {', '.join(r.get('categories', {}))}",
    )
    lines += ["Under the report's seeded random SE(3) (the teacher-on-canonical row: no transform), percent.", ""]
    for category, entry in after["categories"].items():
        old = before.get("categories", {}).get(category, {})
        kept_old = old.get("channels")
        kept = f"channels kept {entry.get('channels')}" + ("" if kept_old is None else f" (was {kept_old})")
        title = f"## {category} ({entry.get('data')}, n={entry.get('n_test')}; {kept})"
        lines += _keypoint_rows(title, labels, old.get("rows", {}), entry["rows"], before_name, after_name)
    if "real_airplanes" in after:
        title = f"## Real-shape transfer: procedural-airplane models on the {after['real_airplanes']['n']} real KeypointNet airplanes"
        lines += _keypoint_rows(title, labels, before.get("real_airplanes", {}).get("rows", {}), after["real_airplanes"]["rows"], before_name, after_name)
    return "\n".join(lines)


TABLES: dict[str, Callable[[dict, dict, str, str], str]] = {"manipulation": manipulation_table, "keypoints": keypoints_table}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("kind", choices=sorted(TABLES))
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--names", default="before,after", help="column names of the two reports")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    names = args.names.split(",")
    if len(names) != 2:
        parser.error(f"--names needs two comma-separated names, got {args.names!r}")
    text = TABLES[args.kind](json.loads(args.before.read_text()), json.loads(args.after.read_text()), *names)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
