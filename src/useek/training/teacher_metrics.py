"""What a teacher's channels do on the validation split, measured every epoch.

Skeleton Merger's loss says how well the skeletons cover the cloud, not whether the keypoints sit
on distinct semantic parts. Two failure modes only show up on keypoints:

* **collapse**: two channels land on the same part of every shape (their keypoints a few
  centimetres apart), so the teacher has fewer distinct keypoints than it has channels;
* **wrong parts**: channels are consistent (high DAS) but sit between the annotated parts.

:class:`TeacherValidation` measures both on the canonical validation clouds (the same clouds,
sampling and normalisation as training): the pooled mIoU of all channels, the mIoU of the best
``keep`` channels (chosen by validation hit rate, as :mod:`useek.training.channels` does), and
the channel separation (the smallest mean distance between two kept channels' keypoints, in the
unit-sphere frame; every channel is kept in a category without annotations). The separation
decides a collapse (:data:`COLLAPSE_SEPARATION`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from useek.evaluation.metrics import pooled_miou
from useek.evaluation.protocol import THRESHOLD_FACTOR

COLLAPSE_SEPARATION = 0.08
"""A teacher whose closest two channels lie nearer than this on average (unit-sphere units, the
cloud's radius is 1) has collapsed two channels onto one part."""


def channel_separation(keypoints: np.ndarray) -> tuple[float, tuple[int, int]]:
    """Smallest mean distance between two channels, and that pair.

    Args:
        keypoints: (S, K, 3) keypoints of S shapes in a common normalised frame, K >= 2.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim != 3 or kp.shape[2] != 3 or kp.shape[1] < 2 or kp.shape[0] == 0:
        raise ValueError(f"keypoints must be (S, K>=2, 3) with S >= 1, got {kp.shape}")
    mean_d = np.linalg.norm(kp[:, :, None, :] - kp[:, None, :, :], axis=-1).mean(axis=0)
    np.fill_diagonal(mean_d, np.inf)
    i, j = np.unravel_index(int(np.argmin(mean_d)), mean_d.shape)
    return float(mean_d[i, j]), (int(min(i, j)), int(max(i, j)))


def hit_rates(keypoints: list[np.ndarray], gts: list[np.ndarray], thresholds: np.ndarray) -> np.ndarray:
    """Per channel, the fraction of shapes where it lies within the threshold of some annotated
    keypoint (K,)."""
    hits = np.zeros(keypoints[0].shape[0])
    for kp, gt, t in zip(keypoints, gts, thresholds, strict=True):
        hits += np.linalg.norm(kp[:, None] - gt[None], axis=-1).min(axis=1) <= t
    return hits / len(keypoints)


def best_channels(rates: np.ndarray, keep: int) -> list[int]:
    """The ``keep`` channels with the highest rate (ties: lower channel first), increasing."""
    if not 1 <= keep <= len(rates):
        raise ValueError(f"cannot keep {keep} of {len(rates)} teacher channels")
    return sorted(sorted(range(len(rates)), key=lambda c: (-rates[c], c))[:keep])


@dataclass
class TeacherValidation:
    """Validation clouds with their annotations, ready to score a teacher in one pass.

    Attributes:
        clouds: (S, n, 3) normalised clouds, as the teacher sees them.
        centers, scales: each cloud's normalisation (original = normalised * scale + center).
        gts: each shape's annotated keypoints (original frame), or None for a label-free category.
        thresholds: each shape's evaluation threshold (original frame; unused without ``gts``).
        keep: how many channels the student keeps.
    """

    clouds: torch.Tensor
    centers: np.ndarray
    scales: np.ndarray
    gts: list[np.ndarray] | None
    thresholds: np.ndarray
    keep: int
    indices: object = None  # the encoder's cached neighbour indices of ``clouds``

    def keypoints(self, model: torch.nn.Module, batch: int = 32) -> np.ndarray:
        """The teacher's keypoints (S, K, 3) in the normalised frame."""
        was_training = model.training
        model.eval()
        out = []
        with torch.no_grad():
            for s in range(0, len(self.clouds), batch):
                idx = torch.arange(s, min(s + batch, len(self.clouds)))
                sel = self.indices.select(idx) if self.indices is not None else None
                w, _, _ = model.keypoint_weights(self.clouds[idx], sel)
                out.append(torch.bmm(w, self.clouds[idx]).double().numpy())
        model.train(was_training)
        return np.concatenate(out)

    def metrics(self, model: torch.nn.Module) -> dict[str, float]:
        """``separation_all`` (every channel, :func:`channel_separation`) and ``separation``
        (the kept channels: a teacher with spare channels may have two close ones it does not
        keep); with annotations also ``val_miou`` (all channels) and ``val_miou_kept`` (the best
        ``keep`` channels). Without annotations every channel is kept."""
        normed = self.keypoints(model)
        separation_all = channel_separation(normed)[0]
        if self.gts is None:
            return {"separation_all": separation_all, "separation": separation_all}
        kp = [k * s + c for k, s, c in zip(normed, self.scales, self.centers, strict=True)]
        kept = best_channels(hit_rates(kp, self.gts, self.thresholds), self.keep)
        return {
            "val_miou": pooled_miou(kp, self.gts, self.thresholds),
            "val_miou_kept": pooled_miou([k[kept] for k in kp], self.gts, self.thresholds),
            "separation_all": separation_all,
            "separation": channel_separation(normed[:, kept])[0] if len(kept) > 1 else float("nan"),
        }


def teacher_validation(shapes: list, clouds: np.ndarray, keep: int, annotated: bool = True) -> TeacherValidation:
    """A :class:`TeacherValidation` of ``shapes`` (annotated unless ``annotated`` is False) and
    their resampled clouds (S, n, 3) in the shapes' own frame."""
    from useek.geometry.normalization import normalize_unit_sphere

    normed, centers, scales = [], [], []
    for c in clouds:
        n, norm = normalize_unit_sphere(c)
        normed.append(n)
        centers.append(norm.center)
        scales.append(norm.scale)
    return TeacherValidation(
        clouds=torch.from_numpy(np.stack(normed).astype(np.float32)),
        centers=np.asarray(centers),
        scales=np.asarray(scales),
        gts=[np.asarray(s.keypoints_xyz, dtype=np.float64) for s in shapes] if annotated else None,
        thresholds=np.asarray([THRESHOLD_FACTOR * s.canonical_span() for s in shapes]) if annotated else np.zeros(len(shapes)),
        keep=keep,
    )


__all__ = ["COLLAPSE_SEPARATION", "TeacherValidation", "best_channels", "channel_separation", "hit_rates", "teacher_validation"]
