"""Cloud clean-up before detection: statistical outlier removal, voxel down-sampling, removal of
a dominant plane (a table under the object). Each returns indices into the input, so detected
keypoints stay input points.

Only the outlier removal is rotation-invariant (it reads distances only); a voxel grid and a
RANSAC plane depend on the pose, so with them the detector is no longer exactly equivariant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.geometry.neighbors import knn
from useek.geometry.validation import as_cloud


def statistical_outliers(points: np.ndarray, neighbors: int = 16, std_ratio: float = 2.0) -> np.ndarray:
    """Indices of the points kept: those whose mean distance to their ``neighbors`` nearest
    points is within ``std_ratio`` standard deviations of the cloud's mean."""
    P = as_cloud(points, min_points=2)
    k = min(neighbors + 1, P.shape[0])
    _, dist = knn(P, k)
    mean = dist[:, 1:].mean(axis=1)
    keep = mean <= mean.mean() + std_ratio * mean.std()
    return np.nonzero(keep)[0]


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Indices of one point per occupied voxel of side ``voxel`` (the point nearest the mean of
    its voxel), in increasing order."""
    if not voxel > 0:
        raise ValueError(f"voxel size must be positive, got {voxel}")
    P = as_cloud(points)
    keys = np.floor(P / voxel).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse)
    means = np.stack([np.bincount(inverse, weights=P[:, j]) for j in range(3)], axis=1) / counts[:, None]
    d = np.linalg.norm(P - means[inverse], axis=1)
    order = np.lexsort((d, inverse))
    first = np.ones(order.size, dtype=bool)
    first[1:] = inverse[order][1:] != inverse[order][:-1]
    return np.sort(order[first])


def ransac_plane(points: np.ndarray, threshold: float, iterations: int, rng: np.random.Generator) -> tuple[np.ndarray, float, np.ndarray]:
    """The plane through three of ``points`` with the most points within ``threshold``, over
    ``iterations`` hypotheses drawn from ``rng``: ``(unit normal, offset, inlier mask)`` with
    ``normal . x = offset`` (normal and offset are zero, no inliers, when every draw was degenerate)."""
    P = np.asarray(points)
    best = np.zeros(P.shape[0], dtype=bool)
    best_normal, best_offset = np.zeros(3), 0.0
    for _ in range(iterations):
        a, b, c = P[rng.choice(P.shape[0], 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n = n / norm
        inliers = np.abs((P - a) @ n) <= threshold
        if inliers.sum() > best.sum():
            best, best_normal, best_offset = inliers, n, float(n @ a)
    return best_normal, best_offset, best


def remove_dominant_plane(
    points: np.ndarray, threshold: float, min_fraction: float = 0.2, iterations: int = 200, seed: int = 0
) -> np.ndarray:
    """Indices of the points off the largest plane found by RANSAC (inliers within
    ``threshold``), when that plane holds at least ``min_fraction`` of the points; else all."""
    P = as_cloud(points, min_points=3)
    _, _, best = ransac_plane(P, threshold, iterations, np.random.default_rng(seed))
    if best.sum() < min_fraction * P.shape[0]:
        return np.arange(P.shape[0])
    return np.nonzero(~best)[0]


@dataclass(frozen=True)
class Cleaning:
    """Optional clean-up steps, in the order applied. Sizes are fractions of the cloud's
    bounding-box diagonal.

    Attributes:
        outliers: statistical outlier removal (``neighbors``, ``std_ratio``).
        voxel: voxel side, or None.
        plane: inlier distance of the dominant-plane removal, or None.
    """

    outliers: bool = False
    neighbors: int = 16
    std_ratio: float = 2.0
    voxel: float | None = None
    plane: float | None = None

    def indices(self, points: np.ndarray) -> np.ndarray:
        """Indices of the input points that survive every enabled step."""
        P = as_cloud(points)
        idx = np.arange(P.shape[0])
        diag = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))) or 1.0
        if self.plane is not None:
            idx = idx[remove_dominant_plane(P[idx], self.plane * diag)]
        if self.outliers and idx.size > self.neighbors:
            idx = idx[statistical_outliers(P[idx], self.neighbors, self.std_ratio)]
        if self.voxel is not None:
            idx = idx[voxel_downsample(P[idx], self.voxel * diag)]
        return idx


__all__ = ["Cleaning", "ransac_plane", "remove_dominant_plane", "statistical_outliers", "voxel_downsample"]
