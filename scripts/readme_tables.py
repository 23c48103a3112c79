"""README result tables are copies of their reports: this script writes them, a test checks them.

A block in README.md between

    <!-- results: docs/results/some/table.md -->
    ...
    <!-- /results -->

holds the first markdown table of that report, verbatim. ``python scripts/readme_tables.py``
rewrites every such block from its report; ``--check`` exits 1 (naming the blocks) when one
differs, which is what ``tests/test_docs.py`` runs.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- results: (?P<path>[^ ]+) -->\n)(?P<body>.*?)(<!-- /results -->)", re.S)


def first_table(report: Path) -> str:
    """The first markdown table (consecutive lines starting with ``|``) of ``report``.

    Raises:
        ValueError: the report has no table.
    """
    lines, found = [], False
    for line in report.read_text().splitlines():
        if line.startswith("|"):
            lines.append(line)
            found = True
        elif found:
            break
    if not lines:
        raise ValueError(f"{report}: no markdown table")
    return "\n".join(lines) + "\n"


def render(readme: str, root: Path = ROOT) -> str:
    """``readme`` with every results block replaced by its report's table."""

    def fill(m: re.Match) -> str:
        return m.group(1) + first_table(root / m.group("path")) + m.group(4)

    return BLOCK.sub(fill, readme)


def stale_blocks(readme: str, root: Path = ROOT) -> list[str]:
    """The report paths whose README block differs from the report's table."""
    return [m.group("path") for m in BLOCK.finditer(readme) if m.group("body") != first_table(root / m.group("path"))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report stale blocks (exit 1 if any)")
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md")
    args = parser.parse_args()
    text = args.readme.read_text()
    if args.check:
        stale = stale_blocks(text)
        for path in stale:
            print(f"README table from {path} differs from the report", file=sys.stderr)
        return 1 if stale else 0
    args.readme.write_text(render(text))
    return 0


if __name__ == "__main__":
    sys.exit(main())
