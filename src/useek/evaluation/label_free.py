"""What can be measured without ground truth: equivariance and cross-shape consistency.

For a category with no annotations (a folder of the user's own objects) mIoU cannot be computed.
Two label-free numbers still say whether a detector works:

* **equivariance error**: detect on a canonical cloud and on the same cloud moved by a seeded
  random SE(3) transform ``T`` (the protocol's transforms); the mean distance between ``T`` applied
  to the first keypoints and the second, per keypoint, in units of the cloud's bounding-box
  diagonal. An SE(3)-equivariant detector scores 0 (up to float32);
* **channel consistency**: on aligned shapes each channel should land on the same part, i.e. near
  the same place of the normalised frame. Per channel, the mean distance of its keypoint on a test
  shape (detected under SE(3), mapped back by ``T^-1``) from its mean position over the training
  shapes (detected on their canonical clouds), in units of the bounding-box diagonal; lower is
  more consistent. It only means something when the shapes are aligned (see
  :mod:`useek.data.objects_folder`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.evaluation.protocol import shape_transform
from useek.geometry.transforms import apply_transform, invert_transform


def _diagonal(points: np.ndarray) -> float:
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


@dataclass(frozen=True)
class LabelFreeResult:
    """Label-free metrics of one detector on one split."""

    method: str
    equivariance_error: float
    consistency: list[float]  # per channel

    def to_dict(self) -> dict:
        return {"method": self.method, "equivariance_error": self.equivariance_error, "consistency": self.consistency, "mean_consistency": float(np.mean(self.consistency))}


def label_free_metrics(method, train_shapes: list, test_shapes: list, seed: int = 0) -> LabelFreeResult:
    """:class:`LabelFreeResult` of ``method`` (anything with ``name`` and ``detect(points)``)."""
    if not train_shapes or not test_shapes:
        raise ValueError("label-free metrics need training and test shapes")
    mean = np.mean([np.asarray(method.detect(s.points), dtype=np.float64) / _diagonal(s.points) for s in train_shapes], axis=0)
    eq, spread = [], []
    for i, shape in enumerate(test_shapes):
        T = shape_transform(seed, i)
        diag = _diagonal(shape.points)
        canonical = np.asarray(method.detect(shape.points), dtype=np.float64)
        moved = np.asarray(method.detect(apply_transform(T, shape.points).astype(np.float32)), dtype=np.float64)
        eq.append(np.linalg.norm(apply_transform(T, canonical) - moved, axis=1).mean() / diag)
        back = apply_transform(invert_transform(T), moved) / diag
        spread.append(np.linalg.norm(back - mean, axis=1))
    return LabelFreeResult(getattr(method, "name", "method"), float(np.mean(eq)), np.mean(spread, axis=0).tolist())


__all__ = ["LabelFreeResult", "label_free_metrics"]
