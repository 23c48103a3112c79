"""Nearest-neighbour queries through scipy's KD-tree.

Neighbour sets depend only on distances, so they are identical for a cloud in any pose; ties are
broken by index, which keeps them deterministic.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from useek.geometry.validation import as_cloud, check_count


def knn(points: np.ndarray, k: int, queries: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest ``points`` of each query (default: of each point itself).

    Returns:
        ``(indices, distances)``, both (M, k), sorted by distance. When ``queries`` is None the
        point itself is its own first neighbour.
    """
    P = as_cloud(points)
    Q = P if queries is None else as_cloud(queries, name="queries")
    check_count(k, P.shape[0], "neighbours")
    dist, idx = cKDTree(P).query(Q, k=k)
    if k == 1:
        dist, idx = dist[:, None], idx[:, None]
    return idx.astype(np.int64), dist


def radius_neighbors(points: np.ndarray, radius: float, queries: np.ndarray | None = None) -> list[np.ndarray]:
    """Sorted index arrays of the ``points`` within ``radius`` of each query."""
    if not np.isfinite(radius) or radius <= 0:
        raise ValueError(f"radius must be a positive finite number, got {radius!r}")
    P = as_cloud(points)
    Q = P if queries is None else as_cloud(queries, name="queries")
    hits = cKDTree(P).query_ball_point(Q, r=radius)
    return [np.asarray(sorted(h), dtype=np.int64) for h in hits]


def nearest_distance(points: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Distance (M,) from each query to its nearest point."""
    _, dist = knn(points, 1, queries)
    return dist[:, 0]
