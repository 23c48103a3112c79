"""The ``useek`` command line (typer). Each command is a thin layer over the library.

:mod:`.common` holds the apps, the options several commands share and the helpers; the commands
live in :mod:`.keypoints`, :mod:`.benchmarks`, :mod:`.grasp` and :mod:`.sim` (importing them registers them).
"""

from __future__ import annotations

from useek.cli import benchmarks, grasp, keypoints, sim  # noqa: F401  (importing registers the commands)
from useek.cli.common import app

__all__ = ["app"]
