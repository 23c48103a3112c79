"""Nearest-neighbour queries: scipy's KD-tree on numpy clouds, and the batched torch helpers of
the networks (gathers, squared distances, sorted k nearest).

Neighbour sets depend only on distances, so they are identical for a cloud in any pose; ties are
broken by index, which keeps them deterministic.

Batched k nearest (:func:`knn_indices`)
---------------------------------------
The networks' neighbour lists are the ``k`` smallest entries of a squared-distance matrix
(``torch.topk``), sorted. On CPU that top-k costs far more than the arithmetic: about 17 us per
row of 2048 candidates. :func:`knn_indices` returns exactly the same lists from a KD-tree query
per cloud (the ``k + 1`` nearest, sorted), which is several times faster for large matrices.
The two agree whenever no two of the ``k + 1`` nearest squared distances of a query lie within
the rounding of the formulas (``KNN_TIE_TOLERANCE`` times ``1 + the largest squared norm``, some
hundred times the float64 rounding of either formula). Where they might not (near-ties,
duplicate points), the whole batch falls back to the top-k of the full matrix, so the result is
always that of the brute force. The KD path runs for float64 CPU tensors with
``KNN_TREE_MIN_PAIRS`` query-source pairs or more. :func:`knn_to_centres` does the same for
the nearest FPS centres of every point, from lists the caller already has (see there).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor

from useek.geometry.validation import as_cloud, check_count

__all__ = [
    "KNN_CENTRE_CANDIDATES",
    "KNN_TIE_TOLERANCE",
    "KNN_TREE_MIN_PAIRS",
    "gather",
    "knn",
    "knn_indices",
    "knn_to_centres",
    "nearest_distance",
    "radius_neighbors",
    "smallest",
    "square_distances",
]

#: Two squared distances closer than this (times 1 + the largest squared norm) count as a tie.
KNN_TIE_TOLERANCE = 1e-12
#: Query-source pairs from which :func:`knn_indices` uses a KD-tree (CPU, float64).
KNN_TREE_MIN_PAIRS = 1 << 16
#: Candidate centres per point in :func:`knn_to_centres` (the anchor's nearest centres).
KNN_CENTRE_CANDIDATES = 18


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


# ----------------------------------------------------------------------------------------------
# Batched torch helpers (B, N, C)
# ----------------------------------------------------------------------------------------------


def gather(values: Tensor, index: Tensor) -> Tensor:
    """Rows of ``values`` (B, N, C) at ``index`` (B, ...) -> (B, ..., C); differentiable in ``values``.

    Uses one ``index_select`` on the flattened batch (its backward is an ``index_add``), which is
    faster on CPU than advanced indexing or ``torch.gather`` with an expanded index.
    """
    B, N, C = values.shape
    offset = (torch.arange(B, device=index.device) * N).view(B, *([1] * (index.ndim - 1)))
    flat = (index + offset).reshape(-1)
    return values.reshape(B * N, C).index_select(0, flat).view(*index.shape, C)


def square_distances(a: Tensor, b: Tensor) -> Tensor:
    """Squared Euclidean distances (B, M, N) between ``a`` (B, M, 3) and ``b`` (B, N, 3).

    ``|a|^2 + |b|^2 - 2 a.b`` (one ``baddbmm`` and one in-place add), clamped at 0. For ranking
    and radius tests, not for gradients (use float64 where near-ties matter).
    """
    d = torch.baddbmm((a * a).sum(-1, keepdim=True), a, b.transpose(1, 2), alpha=-2.0)
    d += (b * b).sum(-1).unsqueeze(1)
    return d.clamp_min_(0.0)


def smallest(d: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """``(values, indices)`` of the ``k`` smallest entries of the last dimension of ``d``,
    sorted (``k`` clamped to its size)."""
    return d.topk(min(int(k), d.shape[-1]), dim=-1, largest=False, sorted=True)


def knn_indices(queries: Tensor, sources: Tensor, k: int, distances: Tensor | None = None) -> Tensor:
    """Indices (B, Q, min(k, S)) of the ``k`` nearest ``sources`` (B, S, 3) of every query
    (B, Q, 3), sorted by distance. No autograd.

    The result is ``smallest(distances, k).indices``, ``distances`` (B, Q, S) being the squared
    distances (default: :func:`square_distances`); see the module docstring for how a KD-tree
    gives the same lists faster.
    """
    with torch.no_grad():
        k = min(int(k), sources.shape[1])
        if _tree_worthwhile(queries, sources):
            idx = _knn_tree(queries.detach().numpy(), sources.detach().numpy(), k)
            if idx is not None:
                return torch.from_numpy(idx)
        d = square_distances(queries, sources) if distances is None else distances
        return smallest(d, k).indices


def _tree_worthwhile(queries: Tensor, sources: Tensor) -> bool:
    return (
        queries.device.type == "cpu"
        and sources.device.type == "cpu"
        and queries.dtype == sources.dtype == torch.float64
        and queries.shape[1] * sources.shape[1] >= KNN_TREE_MIN_PAIRS
    )


def _knn_tree(queries: np.ndarray, sources: np.ndarray, k: int) -> np.ndarray | None:
    """Sorted k-NN indices (B, Q, k) from one KD-tree per cloud, or None if any query has two of
    its ``k + 1`` nearest squared distances within the tie tolerance."""
    B, Q, _ = queries.shape
    S = sources.shape[1]
    span = min(k + 1, S)  # the first point left out separates the set from the rest
    scale = 1.0 + max(float((queries * queries).sum(-1).max()), float((sources * sources).sum(-1).max()))
    tol = KNN_TIE_TOLERANCE * scale
    out = np.empty((B, Q, k), dtype=np.int64)
    for b in range(B):
        dist, idx = cKDTree(sources[b], balanced_tree=False, compact_nodes=False).query(queries[b], k=span)
        if span == 1:
            dist, idx = dist[:, None], idx[:, None]
        sq = dist * dist
        if span > 1 and not (sq[:, 1:] > sq[:, :-1] + tol).all():
            return None
        out[b] = idx[:, :k]
    return out


def knn_to_centres(
    points: Tensor, centres: Tensor, rows: Tensor, centre_points: Tensor, k: int, centre_centres: Tensor | None = None
) -> Tensor:
    """Indices (B, N, min(k, M)) of the ``k`` nearest ``centres`` (B, M, 3) of every point
    (B, N, 3), sorted: the same lists as ``knn_indices(points, centres, k)``, faster when the
    centres are an FPS subset of the points whose distance rows are known. No autograd.

    ``rows`` (B, M, N) are the squared distances from every centre to every point (FPS gives
    them) and ``centre_points`` (B, M, p) the nearest points of every centre (a sorted k-NN
    list, e.g. that of the level's down convolution). Each point is anchored at a centre whose
    list holds it; its candidates are the nearest centres of that anchor (``centre_centres``
    (B, M, c), sorted k-NN lists among the centres, when the caller has them with
    ``c > k + 1``; else the ``max(KNN_CENTRE_CANDIDATES, k + 2)`` nearest, from a KD-tree). They are
    complete when ``d(anchor, farthest candidate) - d(anchor, point)`` exceeds the distance to
    the point's ``k + 1``-th candidate (triangle inequality). Points where that bound fails, or
    that no list holds, are searched with a KD-tree; any near-tie sends the batch to
    :func:`knn_indices`.
    """
    with torch.no_grad():
        k = min(int(k), centres.shape[1])
        if _tree_worthwhile(points, centres) and rows.dtype == torch.float64 and centres.shape[1] > KNN_CENTRE_CANDIDATES:
            cc = None if centre_centres is None or centre_centres.shape[-1] <= k + 1 else centre_centres.numpy()
            args = (points.detach().numpy(), centres.detach().numpy(), rows.detach().numpy(), centre_points.numpy())
            idx = _knn_to_centres_np(*args, k, cc)
            if idx is not None:
                return torch.from_numpy(idx)
        return knn_indices(points, centres, k)


def _knn_to_centres_np(
    P: np.ndarray, C: np.ndarray, R: np.ndarray, near: np.ndarray, k: int, near_cc: np.ndarray | None
) -> np.ndarray | None:
    B, N, _ = P.shape
    M = C.shape[1]
    span = min(k + 1, M)
    scale = 1.0 + max(float((P * P).sum(-1).max()), float((C * C).sum(-1).max()))
    tol = KNN_TIE_TOLERANCE * scale
    margin = np.sqrt(tol)  # in distance: (d + margin)^2 - d^2 >= tol
    cols = np.arange(N)
    out = np.empty((B, N, k), dtype=np.int64)
    for b in range(B):
        tree = cKDTree(C[b], balanced_tree=False, compact_nodes=False)
        if near_cc is None:
            # (M, K), each centre first; K > span so that the candidates can hold the k + 1 nearest
            reach, lists_cc = tree.query(C[b], k=min(M, max(KNN_CENTRE_CANDIDATES, span + 1)))
            reach = reach[:, -1]
        else:
            lists_cc = near_cc[b]
            reach = np.sqrt(((C[b][lists_cc[:, -1]] - C[b]) ** 2).sum(-1))  # every other centre is as far
        anchor = np.full(N, -1, dtype=np.int64)
        lists = near[b]
        anchor[lists[:, ::-1].T.ravel()] = np.tile(np.arange(M), lists.shape[1])  # nearer ranks written last
        held = anchor >= 0
        anchor[~held] = 0
        cand = lists_cc[anchor]  # (N, K)
        flat = R[b].ravel()
        vals = np.take(flat, cand * N + cols[:, None])
        order = np.argsort(vals, axis=1)[:, :span]
        top = np.take_along_axis(cand, order, 1)
        sq = np.take_along_axis(vals, order, 1)
        d_anchor = np.sqrt(np.maximum(np.take(flat, anchor * N + cols), 0.0))
        d_last = np.sqrt(np.maximum(sq[:, -1], 0.0))
        ok = held & (reach[anchor] - d_anchor > d_last + margin) & (sq[:, 1:] > sq[:, :-1] + tol).all(axis=1)
        if not ok.all():
            redo = np.flatnonzero(~ok)
            dist, idx = tree.query(P[b][redo], k=span)
            dist, idx = dist.reshape(len(redo), span), idx.reshape(len(redo), span)
            if span > 1 and not (np.diff(dist * dist, axis=1) > tol).all():
                return None
            top[redo] = idx
        out[b] = top[:, :k]
    return out
