"""Shared fixtures: the real-data root and a single torch thread for deterministic, fast tests."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("USEEK_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))
KEYPOINTNET_ROOT = SHARED_DATA / "keypointnet"


@pytest.fixture(scope="session")
def keypointnet_root() -> Path:
    """The real KeypointNet copy (``../shared/data/keypointnet``); skips the test when absent."""
    if not (KEYPOINTNET_ROOT / "annotations").is_dir():
        pytest.skip(f"real KeypointNet data not found at {KEYPOINTNET_ROOT} (set USEEK_SHARED_DATA)")
    return KEYPOINTNET_ROOT


def _shared_folder(name: str, what: str) -> Path:
    root = SHARED_DATA / name
    if not root.is_dir():
        pytest.skip(f"{what} not found at {root} (set USEEK_SHARED_DATA)")
    return root


@pytest.fixture(scope="session")
def real_objects_root() -> Path:
    """The real object meshes (``../shared/data/real_objects``); skips when absent."""
    return _shared_folder("real_objects", "real objects")


@pytest.fixture(scope="session")
def scanned_objects_root() -> Path:
    """The real scanned objects (``../shared/data/scanned_objects``); skips when absent."""
    return _shared_folder("scanned_objects", "scanned objects")
