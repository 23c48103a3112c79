"""Result tables in README.md and in the docs pages are copies of their reports: this script
writes them, a test checks them.

A block in README.md (or in any page under docs/) between

    <!-- results: docs/results/some/table.md -->
    ...
    <!-- /results -->

holds the first markdown table of that report, verbatim. A block opened by

    <!-- results: docs/results/some/table.md section="noise" -->

holds the first table under the report's heading ``## noise`` (or ``## noise (...)``, a
heading whose title is followed by a bracketed note). Report paths are relative to the
repository root, in every page. ``python scripts/readme_tables.py`` rewrites every such block
of every page from its report (running it again changes nothing); ``--check`` exits 1 (naming
the page and the blocks) when one differs, which is what ``tests/test_docs.py`` runs.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"(<!-- results: (?P<path>[^ ]+)(?: section=\"(?P<section>[^\"]+)\")? -->\n)(?P<body>.*?)(<!-- /results -->)", re.S)


def _in_section(lines: list[str], section: str, report: Path) -> list[str]:
    """The lines of ``report`` after its heading titled ``section`` (up to the next heading).

    Raises:
        ValueError: no such heading, or more than one.
    """
    starts = [i for i, line in enumerate(lines) if re.fullmatch(rf"#+ {re.escape(section)}( \(.*\))?", line)]
    if len(starts) != 1:
        raise ValueError(f"{report}: {len(starts)} headings titled {section!r} (want exactly one)")
    rest = lines[starts[0] + 1 :]
    ends = [i for i, line in enumerate(rest) if line.startswith("#")]
    return rest[: ends[0]] if ends else rest


def first_table(report: Path, section: str | None = None) -> str:
    """The first markdown table (consecutive lines starting with ``|``) of ``report``, or of
    its section headed ``section`` when given.

    Raises:
        ValueError: the report (or the section) has no table, or the section is not one heading.
    """
    lines = report.read_text().splitlines()
    if section is not None:
        lines = _in_section(lines, section, report)
    table: list[str] = []
    for line in lines:
        if line.startswith("|"):
            table.append(line)
        elif table:
            break
    if not table:
        raise ValueError(f"{report}: no markdown table" + (f" under {section!r}" if section else ""))
    return "\n".join(table) + "\n"


def _table_of(m: re.Match, root: Path) -> str:
    return first_table(root / m.group("path"), m.group("section"))


def _name(m: re.Match) -> str:
    return m.group("path") + (f" ({m.group('section')})" if m.group("section") else "")


def render(readme: str, root: Path = ROOT) -> str:
    """``readme`` with every results block replaced by its report's table."""
    return BLOCK.sub(lambda m: m.group(1) + _table_of(m, root) + m.group(5), readme)


def stale_blocks(readme: str, root: Path = ROOT) -> list[str]:
    """The blocks (report path, and section if any) whose README table differs from the report's."""
    return [_name(m) for m in BLOCK.finditer(readme) if m.group("body") != _table_of(m, root)]


def pages_with_blocks(root: Path = ROOT) -> list[Path]:
    """README.md and every markdown page under ``docs/`` that holds a results block."""
    candidates = [root / "README.md", *sorted((root / "docs").rglob("*.md"))]
    return [p for p in candidates if p.is_file() and BLOCK.search(p.read_text())]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report stale blocks (exit 1 if any)")
    parser.add_argument("--page", type=Path, action="append", help="only this page (default: README.md and every docs page with a block)")
    args = parser.parse_args()
    stale_any = False
    for page in args.page or pages_with_blocks():
        text = page.read_text()
        if args.check:
            for path in stale_blocks(text):
                stale_any = True
                print(f"{page.relative_to(ROOT) if page.is_relative_to(ROOT) else page}: the table from {path} differs from the report", file=sys.stderr)
        else:
            page.write_text(render(text))
    return 1 if stale_any else 0


if __name__ == "__main__":
    sys.exit(main())
