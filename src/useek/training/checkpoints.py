"""Atomic, code-free model files: safetensors weights + a JSON config, and resumable state.

* ``model.safetensors`` + ``config.json``: what a run ships (loading never executes code).
* ``last.ckpt``: the resumable training state (model, optimizer, epoch, best score, history),
  written with ``torch.save`` and read back with ``weights_only=True``.
Every file is written to a temporary name and moved into place, so a kill never leaves a
half-written file behind.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from useek import io as _io
from useek.io import DataFormatError, atomic_write_bytes, atomic_write_json  # noqa: F401 (re-exported)

MODEL_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
STATE_FILE = "last.ckpt"


class CheckpointError(ValueError):
    """A model or checkpoint file is missing, corrupted, or does not match what was asked."""


def read_json(path: Path, what: str = "file") -> dict:
    """Read a JSON object, raising :class:`CheckpointError` naming the file on any problem."""
    path = Path(path)
    try:
        return _io.read_json(path)
    except FileNotFoundError:
        raise CheckpointError(f"{what} not found: {path}") from None
    except DataFormatError as exc:
        if exc.reason.startswith("expected a JSON"):
            raise CheckpointError(f"{what} {path} must hold a JSON object") from exc
        where = f" (line {exc.line}, column {exc.column})" if exc.line is not None else ""
        raise CheckpointError(f"{what} {path} is not valid JSON: {exc.reason}{where}") from exc


def save_weights(path: Path, model: torch.nn.Module, metadata: dict[str, str] | None = None) -> None:
    """Atomically save a model's state dict as safetensors."""
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        save_file(state, tmp, metadata=metadata)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_weights(path: Path, model: torch.nn.Module) -> None:
    """Load safetensors weights into ``model``, refusing truncated files or mismatched tensors."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"model weights not found: {path}")
    try:
        state = load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"model weights {path} are corrupted or not safetensors: {exc}") from exc
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = sorted(k for k in set(expected) & set(state) if expected[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        raise CheckpointError(
            f"model weights {path} do not match the architecture in its config: "
            f"missing {missing[:5]}, unexpected {unexpected[:5]}, wrong shape {wrong[:5]}"
        )
    model.load_state_dict(state)


def save_state(path: Path, state: dict[str, Any]) -> None:
    """Atomically save a resumable training state (tensors, numbers, strings, lists, dicts)."""
    import io

    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_state(path: Path) -> dict[str, Any]:
    """Load a training state with ``weights_only=True`` (no code from the file runs)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint to resume from: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for truncated or foreign files
        raise CheckpointError(f"checkpoint {path} is corrupted or not a useek checkpoint: {exc}") from exc


def array_fingerprint(*arrays: Any) -> str:
    """A short SHA-256 fingerprint of arrays and strings (training data identity)."""
    import numpy as np

    h = hashlib.sha256()
    for a in arrays:
        if isinstance(a, str):
            h.update(a.encode())
        else:
            arr = np.ascontiguousarray(np.asarray(a))
            h.update(str(arr.shape).encode())
            h.update(arr.tobytes())
    return h.hexdigest()[:16]
