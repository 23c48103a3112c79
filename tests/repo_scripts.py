"""Loading the repository's scripts in tests: benchmarks and scripts are files, not a package."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

REPO_ROOT = Path(__file__).resolve().parents[1]


def load_repo_script(relative: str) -> ModuleType:
    """The module of the script at ``relative`` from the repository root (e.g.
    ``"benchmarks/pick_offsets.py"``), executed afresh."""
    path = REPO_ROOT / relative
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
