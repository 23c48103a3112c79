"""Local rigid registration of two partial clouds that already nearly overlap: trimmed
point-to-point ICP (pure numpy/scipy).

Each iteration pairs every source point with its nearest target point, keeps the pairs closer than
``trim`` times their median distance (and at most ``max_distance``), so that the parts one view
has and the other lacks do not pull, and refits the rigid motion on them (Kabsch). It is meant for
small motions (centimetres, a few tenths of a radian): a held object seen again after it slipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.geometry.transforms import make_transform, rigid_fit


@dataclass(frozen=True)
class ICPResult:
    """The motion (4x4) that maps the source onto the target, the median distance of the kept
    pairs after it, the fraction of source points kept, and the iterations run."""

    transform: np.ndarray
    median_distance: float
    overlap: float
    iterations: int


def trimmed_icp(
    source: np.ndarray, target: np.ndarray, iterations: int = 30, trim: float = 2.5, max_distance: float = 0.03, tolerance: float = 1e-6
) -> ICPResult:
    """Register ``source`` (N, 3) onto ``target`` (M, 3) from the identity (see the module docstring).

    Raises:
        ValueError: clouds that are not (N, 3) with at least 3 finite points, or bad settings.
    """
    from scipy.spatial import cKDTree

    S, T = np.asarray(source, dtype=np.float64), np.asarray(target, dtype=np.float64)
    for name, P in (("source", S), ("target", T)):
        if P.ndim != 2 or P.shape[1] != 3 or len(P) < 3 or not np.isfinite(P).all():
            raise ValueError(f"trimmed_icp: the {name} must be (N, 3) with at least 3 finite points, got shape {P.shape}")
    if iterations < 1 or not trim > 0 or not max_distance > 0:
        raise ValueError("trimmed_icp needs iterations >= 1, trim > 0 and max_distance > 0")
    tree = cKDTree(T)
    total = np.eye(4)
    moved = S
    step = 0
    keep = np.ones(len(S), dtype=bool)
    for step in range(1, iterations + 1):
        dist, idx = tree.query(moved)
        keep = dist <= min(trim * float(np.median(dist)), max_distance)
        if keep.sum() < 3:
            break
        delta = rigid_fit(moved[keep], T[idx[keep]])
        moved = moved @ delta[:3, :3].T + delta[:3, 3]
        total = delta @ total
        if np.linalg.norm(delta[:3, 3]) < tolerance and np.abs(delta[:3, :3] - np.eye(3)).max() < tolerance:
            break
    dist, _ = tree.query(moved)
    kept = dist <= min(trim * float(np.median(dist)), max_distance)
    return ICPResult(make_transform(total[:3, :3], total[:3, 3]), float(np.median(dist[kept])) if kept.any() else float("inf"), float(kept.mean()), step)


__all__ = ["ICPResult", "trimmed_icp"]
