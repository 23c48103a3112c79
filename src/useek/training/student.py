"""Student training: the SE(3)-invariant network learns the teacher's pseudo-label masks.

No rotation augmentation: the network is invariant by construction, so canonical clouds
suffice. Neighbour indices are computed once per cloud and cached (pose-independent).

With a partial-view set (:mod:`useek.training.views`), every shape has ``1 + V`` variants (its
complete cloud and ``V`` rendered views); each time a shape is drawn, one variant is drawn
uniformly from the epoch's generator. For the ``kl`` loss the target of a view is uniform over
its positives (the teacher's weights live on the complete cloud's points).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from useek.checks import check_fields
from useek.models.invariant import InvariantIndices, InvariantNet, InvariantNetConfig
from useek.provenance import portable_path
from useek.training.labels import LabelSet
from useek.training.student_losses import kl_to_teacher, sampled_bce

LOSSES = ("bce", "kl")
SIZES = ("cpu", "original", "tiny")


def student_config(size: str, num_keypoints: int, n_points: int) -> InvariantNetConfig:
    """The network config of a named size."""
    if size == "cpu":
        cfg = InvariantNetConfig.cpu_default(num_keypoints)
    elif size == "original":
        cfg = InvariantNetConfig.original_size(num_keypoints)
    elif size == "tiny":
        cfg = InvariantNetConfig.tiny(num_keypoints)
    else:
        raise ValueError(f"size must be one of {SIZES}, got {size!r}")
    return InvariantNetConfig.from_dict({**cfg.to_dict(), "num_points": n_points})


@dataclass
class StudentSettings:
    """What defines a student run besides the optimiser."""

    loss: str = "bce"
    negative_factor: float = 3.0
    size: str = "cpu"

    def __post_init__(self) -> None:
        check_fields(self)
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        if not self.negative_factor > 0:
            raise ValueError(f"negative factor must be positive, got {self.negative_factor}")


def _indices_for(model: InvariantNet, clouds: torch.Tensor, chunk: int = 32) -> InvariantIndices:
    return InvariantIndices.cat([model.compute_indices(clouds[i : i + chunk]) for i in range(0, len(clouds), chunk)])


class StudentTask:
    """A :class:`~useek.training.loop.TrainingTask` for the student."""

    kind = "student"

    def __init__(self, labels_dir: Path, settings: StudentSettings, views_dir: Path | None = None) -> None:
        self.labels_dir = Path(labels_dir)
        self.labels = LabelSet.load(self.labels_dir)
        self.settings = settings
        ls = self.labels.settings
        self.num_keypoints = len(ls.channels)
        self.model_config = student_config(settings.size, self.num_keypoints, ls.n_points)
        self.arrays = {s: self.labels.subset(s) for s in ("train", "val")}
        self.views_dir = Path(views_dir) if views_dir is not None else None
        self.views = None
        if self.views_dir is not None:
            from useek.training.views import ViewSet

            self.views = ViewSet.load(self.views_dir)
            self.views.check_matches(self.labels)
        self.variants = 1 + (self.views.settings.views if self.views is not None else 0)
        self.points, self.masks, self.weights = {}, {}, {}
        for s, a in self.arrays.items():
            points, masks, weights = a["points"][:, None], a["masks"][:, None], a["teacher_weights"][:, None]
            if self.views is not None:
                keep = self.labels.split == s
                vm = self.views.masks[keep]
                vw = np.swapaxes(vm, 2, 3).astype(np.float32)
                vw /= np.maximum(vw.sum(axis=3, keepdims=True), 1.0)
                points = np.concatenate([points, self.views.points[keep]], axis=1)
                masks = np.concatenate([masks, vm], axis=1)
                weights = np.concatenate([weights, vw], axis=1)
            # flattened: row shape * variants + variant
            self.points[s] = torch.from_numpy(points.reshape(-1, *points.shape[2:])).float()
            self.masks[s] = torch.from_numpy(masks.reshape(-1, *masks.shape[2:]))
            self.weights[s] = torch.from_numpy(np.ascontiguousarray(weights.reshape(-1, *weights.shape[2:]))).float()
        self.n_train, self.n_val = len(self.arrays["train"]["points"]), len(self.arrays["val"]["points"])
        probe = InvariantNet(self.model_config)
        self.indices = {s: _indices_for(probe, p) if len(p) else None for s, p in self.points.items()}

    def build_model(self) -> InvariantNet:
        return InvariantNet(self.model_config)

    def batch(self, split: str, indices: torch.Tensor, generator: torch.Generator) -> dict[str, Any]:
        rows = indices * self.variants
        if self.variants > 1:
            rows = rows + torch.randint(0, self.variants, (len(indices),), generator=generator)
        masks = self.masks[split][rows]
        return {
            "points": self.points[split][rows],
            "indices": self.indices[split].select(rows),
            "masks": masks,
            "weights": self.weights[split][rows],
            "noise": torch.rand(masks.shape, generator=generator),
        }

    def loss(self, model: torch.nn.Module, batch: dict[str, Any]) -> tuple[torch.Tensor, dict[str, float]]:
        logits = model(batch["points"], batch["indices"])
        if self.settings.loss == "kl":
            loss = kl_to_teacher(logits, batch["weights"])
        else:
            loss = sampled_bce(logits, batch["masks"], batch["noise"], self.settings.negative_factor)
        return loss, {}

    def run_config(self) -> dict[str, Any]:
        ls = self.labels.settings
        return {
            "kind": self.kind,
            "category": ls.category,
            "num_keypoints": self.num_keypoints,
            "channels": list(ls.channels),
            "n_points": ls.n_points,
            "normalization": "unit_sphere",
            "loss": self.settings.loss,
            "negative_factor": self.settings.negative_factor,
            "size": self.settings.size,
            "model": self.model_config.to_dict(),
            "data": {
                "labels": portable_path(self.labels_dir),
                "teacher_fingerprint": ls.teacher_fingerprint,
                "data_fingerprint": ls.data_fingerprint,
                "channels": list(ls.channels),
                "expansion": ls.expansion,
                "threshold": ls.threshold,
                "n_train": self.n_train,
                "n_val": self.n_val,
            },
            "views": None if self.views is None else {"dir": portable_path(self.views_dir), "views": self.views.settings.views, "kinds": self.views.settings.kinds, "seed": self.views.settings.seed},
            "teacher_run": ls.teacher_run,
            "data_root": ls.data_root,
        }


def student_model_from_config(config: dict[str, Any]) -> InvariantNet:
    """Build an (untrained) student from a run's ``config.json`` contents."""
    return InvariantNet(InvariantNetConfig.from_dict(config["model"]))
