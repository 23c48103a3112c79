"""One table of the ``useek sim evaluate`` runs in a folder: each subfolder's ``summary.json`` (a
report of its own: it records its command and code version) as a row, with the grasp and
overall success and the failures by kind. Writes ``FOLDER/table.md``.

    python benchmarks/summaries_table.py docs/results/manipulation/knife_roll --title "The knife's roll"
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def summaries(folder: Path) -> list[tuple[str, dict[str, Any]]]:
    """``(subfolder name, summary)`` of every subfolder of ``folder`` with a ``summary.json``, by name.

    Raises:
        ValueError: none, or a summary that records no command (it would not say how it was made).
    """
    found = []
    for path in sorted(Path(folder).glob("*/summary.json")):
        summary = json.loads(path.read_text())
        if not summary.get("command"):
            raise ValueError(f"{path}: records no command")
        found.append((path.parent.name, summary))
    if not found:
        raise ValueError(f"{folder}: no */summary.json")
    return found


def summaries_table(title: str, rows: list[tuple[str, dict[str, Any]]]) -> str:
    lines = [f"# {title}", "", "Every row is a run of its own (its folder's `summary.json` and `episodes.jsonl`), written by the command below it.", "",
             "| run | episodes | grasp | overall | failures | code version |", "|---|---|---|---|---|---|"]
    for name, s in rows:
        fails = ", ".join(f"{k} {v}" for k, v in sorted(s["failures"].items()) if k != "none") or "-"
        lines.append(f"| {name} | {s['episodes']} | {s['grasp_success']:.2f} | {s['overall_success']:.2f} | {fails} | {s.get('code_version', '-')} |")
    lines += ["", "Commands:", ""]
    lines += [f"- {name}: `{s['command']}`" for name, s in rows]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--title", default="Simulation runs")
    args = parser.parse_args(argv)
    text = summaries_table(args.title, summaries(args.folder))
    (args.folder / "table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
