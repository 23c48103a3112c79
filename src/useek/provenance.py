"""What produced a committed result: the code version and the versions of the packages that
decide the numbers. Reports record these beside the command line."""

from __future__ import annotations

import subprocess
from importlib import metadata
from pathlib import Path

#: Packages whose versions a report records (those absent are skipped).
TRACKED_PACKAGES = ("numpy", "scipy", "torch", "open3d-cpu", "pybullet", "ompl", "trimesh")


def code_version() -> str:
    """``git describe --always --dirty`` of the source tree, or ``unknown`` outside a checkout."""
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True, timeout=10, cwd=Path(__file__).parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def package_versions(names: tuple[str, ...] = TRACKED_PACKAGES) -> dict[str, str]:
    """Installed versions of ``names`` (absent ones left out)."""
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def provenance() -> dict[str, object]:
    """``{"code_version": ..., "packages": {...}}`` for a report."""
    return {"code_version": code_version(), "packages": package_versions()}


__all__ = ["TRACKED_PACKAGES", "code_version", "package_versions", "provenance"]
