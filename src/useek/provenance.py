"""What produced a committed result: the code version and the versions of the packages that
decide the numbers. Reports record these beside the command line."""

from __future__ import annotations

import os
import re
import subprocess
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path

#: The checkout this package runs from (src/useek/provenance.py -> the repository root).
REPO_ROOT = Path(__file__).resolve().parents[2]
#: An absolute path inside text: not preceded by a word character, ':' or '/' (so URLs are left).
ABSOLUTE_PATH = re.compile(r"(?<![\w:/.~-])/[\w.@+-]+(?:/[\w.@+-]+)*/?")

#: Packages whose versions a report records (those absent are skipped).
TRACKED_PACKAGES = ("numpy", "scipy", "torch", "open3d-cpu", "pybullet", "ompl", "trimesh", "manifold3d")  # manifold3d: the procedural shapes' union meshes


#: Paths whose changes do not make the code dirty: the reports that the code writes.
OUTPUT_PATHS = ("docs/results",)


def code_version(root: Path = REPO_ROOT) -> str:
    """The commit of the checkout at ``root`` (``git describe --always``), with ``-dirty`` when a tracked
    file outside :data:`OUTPUT_PATHS` differs from it; ``unknown`` outside a checkout. Reports being
    rewritten by a run do not make the run's own code dirty."""
    try:
        described = subprocess.run(["git", "describe", "--always"], capture_output=True, text=True, timeout=10, cwd=root)
        commit = described.stdout.strip()
        if not commit:
            return "unknown"
        excludes = [f":(exclude){p}" for p in OUTPUT_PATHS]
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *excludes], capture_output=True, text=True, timeout=10, cwd=root)
        return f"{commit}-dirty" if status.stdout.strip() else commit
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def committed_file(commit: str, path: str) -> bytes:
    """The bytes of ``path`` (relative to the repository root) as committed at ``commit``.

    Raises:
        subprocess.CalledProcessError: unknown commit, or no such file in it.
    """
    return subprocess.run(["git", "show", f"{commit}:{path}"], cwd=REPO_ROOT, capture_output=True, check=True).stdout


def package_versions(names: tuple[str, ...] = TRACKED_PACKAGES) -> dict[str, str]:
    """Installed versions of ``names`` (absent ones left out)."""
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def portable_path(path: str | os.PathLike[str], root: Path = REPO_ROOT) -> str:
    """``path`` as a report records it: an absolute path becomes relative to the repository
    (``/home/u/useek/data/x`` -> ``data/x``, the shared data beside it -> ``../shared/data``);
    a relative one is kept as given."""
    text = os.fspath(path)
    if not os.path.isabs(text):
        return text
    return os.path.relpath(text, root)


def recorded_path(text: str, root: Path = REPO_ROOT) -> Path:
    """A path recorded by :func:`portable_path`, usable again from any working directory: kept
    when it is absolute or exists as given, else taken relative to the repository."""
    path = Path(text)
    if path.is_absolute() or path.exists():
        return path
    return root / path


def portable_text(text: str, root: Path = REPO_ROOT) -> str:
    """``text`` with every absolute path in it made :func:`portable_path` (commands, notes)."""
    return ABSOLUTE_PATH.sub(lambda m: portable_path(m.group(0), root), text)


def portable_command(argv: Sequence[str], root: Path = REPO_ROOT) -> str:
    """A shell command line from ``argv``, absolute paths made relative to the repository."""
    import shlex

    return " ".join(shlex.quote(portable_text(str(a), root)) for a in argv)


def provenance() -> dict[str, object]:
    """``{"code_version": ..., "packages": {...}}`` for a report."""
    return {"code_version": code_version(), "packages": package_versions()}


def script_provenance(argv: Sequence[str], interpreter: str = "python") -> dict[str, object]:
    """What a report written by a script under ``benchmarks/`` records: the command that ran it
    (``interpreter`` and ``argv``, usually ``sys.argv``, paths made relative to the repository),
    then :func:`provenance`."""
    return {"command": portable_command([interpreter, *argv]), **provenance()}


__all__ = ["ABSOLUTE_PATH", "OUTPUT_PATHS", "REPO_ROOT", "TRACKED_PACKAGES", "code_version", "package_versions", "portable_command", "portable_path", "portable_text", "provenance", "recorded_path", "script_provenance"]
