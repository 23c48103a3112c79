"""Teacher training: Skeleton Merger, self-supervised on canonical (aligned) clouds.

``TeacherTask`` plugs the teacher into :func:`useek.training.loop.fit`: it loads the train and
val splits, brings every cloud to the configured size by deterministic FPS, normalises it to
the unit sphere (the normalisation used everywhere), caches the encoder's neighbour indices once
per shape (they do not change under rotation), and computes the composite Chamfer loss. With
``augment="so3"`` every sample gets a fresh random rotation at every step (the "Skeleton Merger
w/ data augmentation" baseline).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from useek.checks import check_fields
from useek.data.categories import get_category
from useek.data.keypointnet import load_category
from useek.models.config import PointNet2Config, SkeletonLossConfig, SkeletonMergerConfig
from useek.models.invariant import InvariantIndices
from useek.models.pointnet2 import PointNet2Indices
from useek.models.skeleton_merger import SkeletonMerger
from useek.provenance import portable_path
from useek.training.checkpoints import array_fingerprint
from useek.training.clouds import random_rotations_torch, resampled_clouds, unit_sphere_batch
from useek.training.skeleton_loss import skeleton_merger_loss
from useek.training.teacher_metrics import TeacherValidation, teacher_validation

AUGMENTATIONS = ("none", "so3")
TEACHER_SIZES = ("cpu", "original", "sprin")


def teacher_model_config(num_keypoints: int, size: str = "cpu", n_points: int = 1024) -> SkeletonMergerConfig:
    """The teacher architecture called ``size``: ``cpu`` (PointNet++ at about half the reference
    widths, the default), ``original`` (the reference sizes) or ``sprin`` (our SE(3)-invariant
    network as the encoder: the "Skeleton Merger w/ SPRIN encoder" baseline)."""
    if size == "cpu":
        return SkeletonMergerConfig(num_keypoints=num_keypoints, encoder=PointNet2Config(num_points=n_points))
    if size == "original":
        return SkeletonMergerConfig.original(num_keypoints)
    if size == "sprin":
        return SkeletonMergerConfig.with_invariant_encoder(num_keypoints, n_points)
    raise ValueError(f"teacher size must be one of {TEACHER_SIZES}, got {size!r}")


@dataclass
class TeacherSettings:
    """What defines a teacher run besides the optimiser."""

    category: str
    num_keypoints: int
    n_points: int = 1024
    augment: str = "none"
    model: SkeletonMergerConfig | None = None
    loss: SkeletonLossConfig = field(default_factory=SkeletonLossConfig)

    def __post_init__(self) -> None:
        check_fields(self)
        get_category(self.category)
        if self.num_keypoints < 2:
            raise ValueError(f"the teacher needs at least 2 keypoints (skeletons join pairs), got {self.num_keypoints}")
        if self.augment not in AUGMENTATIONS:
            raise ValueError(f"augment must be one of {AUGMENTATIONS}, got {self.augment!r}")
        if self.model is None:
            self.model = teacher_model_config(self.num_keypoints, "cpu", self.n_points)
        if self.model.num_keypoints != self.num_keypoints:
            raise ValueError("model config and num_keypoints disagree")


def _indices_for(model: SkeletonMerger, clouds: torch.Tensor, chunk: int = 64) -> PointNet2Indices | InvariantIndices:
    parts = [model.compute_indices(clouds[i : i + chunk]) for i in range(0, len(clouds), chunk)]
    return type(parts[0]).cat(parts)


class TeacherTask:
    """A :class:`~useek.training.loop.TrainingTask` for the Skeleton Merger teacher."""

    kind = "teacher"

    def __init__(self, data_root: Path, settings: TeacherSettings, keep: int | None = None) -> None:
        self.data_root = Path(data_root)
        self.settings = settings
        splits = {s: load_category(self.data_root, settings.category, split=s, semantic_ids=None) for s in ("train", "val")}
        self.model_ids = {s: [sh.model_id for sh in d.shapes] for s, d in splits.items()}
        self.clouds = {
            s: torch.from_numpy(unit_sphere_batch(resampled_clouds(list(d.shapes), settings.n_points)))
            if len(d.shapes)
            else torch.zeros(0, settings.n_points, 3)
            for s, d in splits.items()
        }
        self.n_train, self.n_val = len(self.clouds["train"]), len(self.clouds["val"])
        if self.n_train == 0:
            raise ValueError(f"no training shapes of {settings.category!r} under {self.data_root}")
        probe = SkeletonMerger(settings.model)
        self.indices = {s: _indices_for(probe, c) if len(c) else None for s, c in self.clouds.items()}
        self.validation = self._validation(keep)
        self.fingerprint = array_fingerprint(
            "|".join(self.model_ids["train"]), self.clouds["train"].numpy(), "|".join(self.model_ids["val"])
        )

    def _validation(self, keep: int | None) -> TeacherValidation | None:
        """The validation shapes (with the category's evaluated ids when it has any), or None
        when the split has none: then no keypoint metrics are logged."""
        cat = get_category(self.settings.category)
        annotated = bool(cat.eval_semantic_ids)
        try:
            shapes = list(load_category(self.data_root, cat.name, split="val", semantic_ids="eval" if annotated else None).shapes)
        except (ValueError, KeyError):
            return None
        if not shapes:
            return None
        k = self.settings.num_keypoints
        keep = min(k, keep or cat.student_keypoints or len(cat.eval_semantic_ids)) if annotated else k
        validation = teacher_validation(shapes, resampled_clouds(shapes, self.settings.n_points), keep, annotated)
        validation.indices = _indices_for(SkeletonMerger(self.settings.model), validation.clouds)
        return validation

    def epoch_metrics(self, model: SkeletonMerger) -> dict[str, float]:
        """Keypoint metrics of the validation split (:class:`TeacherValidation`), logged per
        epoch; empty without annotated validation shapes."""
        return self.validation.metrics(model) if self.validation is not None else {}

    def build_model(self) -> SkeletonMerger:
        return SkeletonMerger(self.settings.model)

    def batch(self, split: str, indices: torch.Tensor, generator: torch.Generator) -> dict[str, Any]:
        points = self.clouds[split][indices]
        if split == "train" and self.settings.augment == "so3":
            rot = random_rotations_torch(len(indices), generator)
            points = points @ rot.transpose(1, 2)
        return {"points": points, "indices": self.indices[split].select(indices)}

    def loss(self, model: torch.nn.Module, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        out = model(batch["points"], batch["indices"])
        total, parts = skeleton_merger_loss(batch["points"], out, self.settings.loss)
        return total, {k: float(v.detach()) for k, v in parts.items() if k != "total"}

    def run_config(self) -> dict[str, Any]:
        s = self.settings
        return {
            "kind": self.kind,
            "category": s.category,
            "num_keypoints": s.num_keypoints,
            "n_points": s.n_points,
            "normalization": "unit_sphere",
            "augment": s.augment,
            "model": s.model.to_dict(),
            "loss": s.loss.to_dict(),
            "data": {
                "root": portable_path(self.data_root),
                "fingerprint": self.fingerprint,
                "n_train": self.n_train,
                "n_val": self.n_val,
            },
        }


def teacher_model_from_config(config: dict[str, Any]) -> SkeletonMerger:
    """Build an (untrained) teacher from a run's ``config.json`` contents."""
    return SkeletonMerger(SkeletonMergerConfig.from_dict(config["model"]))


__all__ = ["AUGMENTATIONS", "TEACHER_SIZES", "TeacherSettings", "teacher_model_config", "TeacherTask", "teacher_model_from_config"]
