"""Two manipulation reports side by side: grasp / overall success per task and method.

Reads two ``results.json`` files written by ``useek sim benchmark`` and writes a markdown table
with the numbers of both and their difference (nothing is typed in by hand):

    python benchmarks/compare_manipulation.py docs/results/manipulation/previous/results.json \\
        docs/results/manipulation/results.json --out docs/results/manipulation/comparison.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from useek.provenance import portable_command


def comparison_table(before: dict, after: dict, before_name: str, after_name: str) -> str:
    lines = [
        f"# Manipulation: {before_name} against {after_name}",
        "",
        f"Command: `{portable_command(['python', *sys.argv])}`",
        "",
        f"- {before_name}: `{before.get('command', '?')}` ({before.get('episodes')} {before.get('episodes_kind', 'all poses')} episodes, code {before.get('code_version', 'unknown')})",
        f"- {after_name}: `{after.get('command', '?')}` ({after.get('episodes')} {after.get('episodes_kind', 'all poses')} episodes, code {after.get('code_version', 'unknown')})",
        "",
        f"| task | method | grasp {before_name} | grasp {after_name} | overall {before_name} | overall {after_name} | overall change |",
        "|---|---|---|---|---|---|---|",
    ]
    for category, methods in after["categories"].items():
        for method, s in methods.items():
            old = before.get("categories", {}).get(category, {}).get(method)
            og = "-" if old is None else f"{old['grasp_success']:.2f}"
            oo = "-" if old is None else f"{old['overall_success']:.2f}"
            delta = "-" if old is None else f"{s['overall_success'] - old['overall_success']:+.2f}"
            lines.append(f"| {category} | {method} | {og} | {s['grasp_success']:.2f} | {oo} | {s['overall_success']:.2f} | {delta} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--names", default="before,after", help="column names of the two reports")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    before_name, after_name = args.names.split(",")
    text = comparison_table(json.loads(args.before.read_text()), json.loads(args.after.read_text()), before_name, after_name)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
