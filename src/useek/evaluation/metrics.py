"""Keypoint metrics of the paper: pooled mIoU, its threshold curve, and the dual alignment score.

All functions are pure: they take predicted and ground-truth keypoints already in one frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def _pairwise(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    pred = np.asarray(pred, dtype=np.float64).reshape(-1, 3)
    gt = np.asarray(gt, dtype=np.float64).reshape(-1, 3)
    return np.linalg.norm(pred[:, None, :] - gt[None, :, :], axis=-1)


def iou_counts(pred: np.ndarray, gt: np.ndarray, threshold: float) -> tuple[int, int, int]:
    """Counts ``(n_gt, false_negatives, false_positives)`` for one shape.

    A prediction farther than ``threshold`` from every ground-truth keypoint is a false
    positive; a ground-truth keypoint farther than it from every prediction is a false negative.
    """
    gt = np.asarray(gt, dtype=np.float64).reshape(-1, 3)
    pred = np.asarray(pred, dtype=np.float64).reshape(-1, 3)
    if not (np.isfinite(gt).all() and np.isfinite(pred).all()):
        raise ValueError("keypoints contain NaN or infinite values")
    if gt.shape[0] == 0:
        return 0, 0, int(pred.shape[0])
    if pred.shape[0] == 0:
        return int(gt.shape[0]), int(gt.shape[0]), 0
    d = _pairwise(pred, gt)
    fp = int((d.min(axis=1) > threshold).sum())
    fn = int((d.min(axis=0) > threshold).sum())
    return int(gt.shape[0]), fn, fp


def pooled_miou(
    preds: Sequence[np.ndarray], gts: Sequence[np.ndarray], thresholds: Sequence[float] | np.ndarray
) -> float:
    """mIoU pooled over a category: ``sum(NGT - FN) / sum(NGT + FP)``.

    Args:
        preds: per shape, predicted keypoints (K, 3).
        gts: per shape, ground-truth keypoints (G, 3).
        thresholds: per shape, the absolute distance threshold.
    """
    if not (len(preds) == len(gts) == len(thresholds)):
        raise ValueError(
            f"preds, gts and thresholds must have one entry per shape, got {len(preds)}, {len(gts)}, {len(thresholds)}"
        )
    if len(preds) == 0:
        raise ValueError("no shapes to evaluate")
    hit = total = 0
    for p, g, t in zip(preds, gts, thresholds, strict=True):
        n_gt, fn, fp = iou_counts(p, g, float(t))
        hit += n_gt - fn
        total += n_gt + fp
    return float(hit / total) if total else 0.0


def threshold_curve(
    preds: Sequence[np.ndarray],
    gts: Sequence[np.ndarray],
    spans: Sequence[float] | np.ndarray,
    factors: Sequence[float] | np.ndarray,
) -> np.ndarray:
    """Pooled mIoU at ``threshold = factor x span`` for each factor; returns (len(factors),)."""
    spans = np.asarray(spans, dtype=np.float64)
    return np.array([pooled_miou(preds, gts, spans * f) for f in factors])


def nearest_index_vectors(preds: np.ndarray, gts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For stacked shapes (S, K, 3) and (S, G, 3): the nearest-GT index of every prediction (S, K)
    and the nearest-prediction index of every GT (S, G)."""
    preds = np.asarray(preds, dtype=np.float64)
    gts = np.asarray(gts, dtype=np.float64)
    if preds.ndim != 3 or gts.ndim != 3 or preds.shape[0] != gts.shape[0]:
        raise ValueError(f"expected (S, K, 3) and (S, G, 3), got {preds.shape} and {gts.shape}")
    d = np.linalg.norm(preds[:, :, None, :] - gts[:, None, :, :], axis=-1)
    return d.argmin(axis=2), d.argmin(axis=1)


def _pairwise_agreement(index_vectors: np.ndarray) -> float:
    """Mean over all unordered shape pairs of the fraction of equal entries."""
    S = index_vectors.shape[0]
    if S < 2:
        raise ValueError("the dual alignment score needs at least two shapes")
    # count, per position, how many shapes share each index value: pairs agreeing = sum c(c-1)/2
    agree = 0.0
    for col in index_vectors.T:
        _, counts = np.unique(col, return_counts=True)
        agree += float((counts * (counts - 1) / 2).sum())
    pairs = S * (S - 1) / 2
    return agree / (pairs * index_vectors.shape[1])


def dual_alignment_score(preds: np.ndarray, gts: np.ndarray) -> float:
    """Dual alignment score (DAS) of a method over a category.

    For each shape, the index of the nearest ground-truth keypoint of every predicted channel
    forms a vector; DAS averages how often two shapes agree on those vectors (over all shape
    pairs and channels), and averages that with the reverse direction (nearest prediction of
    every ground-truth keypoint). 1 means every channel always lands on the same semantic part.
    """
    fwd, bwd = nearest_index_vectors(preds, gts)
    return 0.5 * (_pairwise_agreement(fwd) + _pairwise_agreement(bwd))
