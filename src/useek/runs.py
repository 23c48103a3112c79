"""Loading trained runs (``config.json`` + ``model.safetensors``) with checks.

A run folder holds the JSON config written by the trainer and the selected weights. Loading
refuses a missing or corrupted file, a run of another kind (a student folder given as a
teacher), another category, or weights that do not fit the architecture in the config.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from useek.training.checkpoints import CONFIG_FILE, MODEL_FILE, CheckpointError, load_weights, read_json


def read_run_config(run: Path, kind: str | None = None, category: str | None = None) -> dict[str, Any]:
    """The ``config.json`` of a run folder, checked against the expected kind and category."""
    run = Path(run)
    if not run.is_dir():
        raise CheckpointError(f"run folder not found: {run}")
    config = read_json(run / CONFIG_FILE, "run config")
    if kind is not None and config.get("kind") != kind:
        raise CheckpointError(f"{run} is a {config.get('kind')!r} run, not a {kind!r} run")
    if category is not None and config.get("category") != category:
        raise CheckpointError(
            f"{run} was trained on {config.get('category')!r}, not on {category!r}"
        )
    return config


def load_run_model(run: Path, model: torch.nn.Module) -> torch.nn.Module:
    """Load the run's selected weights into ``model`` and put it in eval mode."""
    run = Path(run)
    if not (run / MODEL_FILE).is_file():
        raise CheckpointError(f"{run} has no trained weights ({MODEL_FILE}); has training finished an epoch?")
    load_weights(run / MODEL_FILE, model)
    return model.eval()


def load_teacher(run: Path, category: str | None = None):
    """``(SkeletonMerger in eval mode, config)`` of a teacher run."""
    from useek.training.teacher import teacher_model_from_config

    config = read_run_config(run, "teacher", category)
    try:
        model = teacher_model_from_config(config)
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{run}: the model config is malformed: {exc}") from exc
    return load_run_model(run, model), config
