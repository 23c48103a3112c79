"""Rewrite the absolute paths recorded in committed reports relative to the repository.

Reports written before ``useek.provenance.portable_command`` recorded their commands and data
roots as absolute paths of the machine that ran them. This applies the same
``portable_text`` the writers now use to every string of the JSON and markdown files given (or,
by default, every file under ``docs/results``); numbers and structure are untouched.

    python scripts/portable_reports.py [FILES...] [--check]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from useek.provenance import ABSOLUTE_PATH, REPO_ROOT, portable_text

REPORTS = REPO_ROOT / "docs" / "results"


def rewrite(path: Path) -> bool:
    """Make ``path``'s absolute paths portable in place (the text around them, JSON layout
    included, is kept byte for byte); True when it changed.

    Raises:
        ValueError: a JSON file that the rewrite would turn invalid, or whose values other than
            the paths would change.
    """
    text = path.read_text()
    new = portable_text(text)
    if new == text:
        return False
    if path.suffix == ".json" and _without_paths(json.loads(new)) != _without_paths(json.loads(text)):
        raise ValueError(f"{path}: rewriting its paths would change other values")
    path.write_text(new)
    return True


def _without_paths(value):
    """``value`` with every string blanked (only strings hold paths; numbers must not move)."""
    if isinstance(value, str):
        return ""
    if isinstance(value, list):
        return [_without_paths(v) for v in value]
    if isinstance(value, dict):
        return sorted((_without_paths(v) for v in value.values()), key=repr)
    return value


def report_files(root: Path = REPORTS) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.suffix in (".json", ".md"))


def absolute_paths(path: Path) -> list[str]:
    """The absolute paths written in ``path``."""
    return ABSOLUTE_PATH.findall(path.read_text())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--check", action="store_true", help="only list files with absolute paths (exit 1 if any)")
    args = parser.parse_args()
    files = args.files or report_files()
    if args.check:
        bad = [f for f in files if absolute_paths(f)]
        for f in bad:
            print(f"{f}: {absolute_paths(f)[:3]}", file=sys.stderr)
        return 1 if bad else 0
    for f in files:
        if rewrite(f):
            print(f"rewrote {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
