"""Deterministic, rotation-invariant farthest point sampling (numpy and batched torch).

The first sample is the point farthest from the centroid, a choice that does not depend on the
pose of the cloud; each next sample is the point farthest from those already chosen (ties go to
the lowest index). Hence ``fps(R P + t) == fps(P)`` as index sets, up to floating-point ties.
"""

from __future__ import annotations

import numpy as np
import torch

from useek.geometry.validation import as_cloud, check_count

try:  # optional compiled backend
    import fpsample as _fpsample
except ImportError:  # pragma: no cover - exercised where fpsample is not installed
    _fpsample = None


def farthest_point_sampling(points: np.ndarray, k: int) -> np.ndarray:
    """Indices (k,) of ``k`` farthest-point samples of an (N, 3) cloud, in selection order.

    Uses the compiled ``fpsample`` package when it is installed (about 3x faster) and a
    vectorised numpy loop otherwise; both apply the same rule from the same start.

    Raises:
        ValueError: invalid cloud or ``k`` not in ``1..N``.
    """
    P = as_cloud(points)
    check_count(k, P.shape[0], "FPS samples")
    centred = P - P.mean(axis=0)
    first = int(np.argmax(np.einsum("ij,ij->i", centred, centred)))
    if k == 1:
        return np.array([first], dtype=np.int64)
    if _fpsample is not None:
        return np.asarray(_fpsample.fps_sampling(P.astype(np.float32), k, start_idx=first), dtype=np.int64)
    return _fps_numpy(P, k, first)


def extend_farthest_point_sampling(points: np.ndarray, seeds: np.ndarray, k: int) -> np.ndarray:
    """``k`` indices: the ``seeds`` (in their order) followed by farthest-point samples from
    them (ties to the lowest index). With no seeds it is :func:`farthest_point_sampling`.

    Raises:
        ValueError: invalid cloud, ``k`` not in ``len(seeds)..N``, or seeds out of range.
    """
    P = as_cloud(points)
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
    if seeds.size == 0:
        return farthest_point_sampling(P, k)
    check_count(k, P.shape[0], "FPS samples")
    if k < seeds.size or seeds.min() < 0 or seeds.max() >= P.shape[0]:
        raise ValueError(f"seeds must be {k} or fewer indices into the {P.shape[0]} points, got {seeds.tolist()}")
    nearest = np.min(np.linalg.norm(P[:, None, :] - P[seeds][None], axis=-1), axis=1) ** 2
    chosen = list(seeds)
    while len(chosen) < k:
        nxt = int(np.argmax(nearest))
        chosen.append(nxt)
        np.minimum(nearest, np.einsum("ij,ij->i", P - P[nxt], P - P[nxt]), out=nearest)
    return np.asarray(chosen, dtype=np.int64)


def _fps_numpy(P: np.ndarray, k: int, first: int) -> np.ndarray:
    """The FPS loop on separate coordinate arrays with in-place updates (no temporaries)."""
    X, Y, Z = (np.ascontiguousarray(P[:, i]) for i in range(3))
    chosen = np.empty(k, dtype=np.int64)
    nearest = np.full(P.shape[0], np.inf)
    d, tmp = np.empty(P.shape[0]), np.empty(P.shape[0])
    current = first
    for i in range(k):
        chosen[i] = current
        x, y, z = P[current]
        np.subtract(X, x, out=d)
        np.multiply(d, d, out=d)
        for coord, c in ((Y, y), (Z, z)):
            np.subtract(coord, c, out=tmp)
            np.multiply(tmp, tmp, out=tmp)
            d += tmp
        np.minimum(nearest, d, out=nearest)
        current = int(nearest.argmax())
    return chosen


def farthest_point_sampling_torch(points: torch.Tensor, k: int) -> torch.Tensor:
    """Batched FPS on a (B, N, 3) tensor; returns int64 indices (B, k). No autograd.

    Same rule as :func:`farthest_point_sampling`, vectorised over the batch.
    """
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points: expected shape (B, N, 3), got {tuple(points.shape)}")
    B, N, _ = points.shape
    check_count(k, N, "FPS samples")
    with torch.no_grad():
        P = points.detach()
        centred = P - P.mean(dim=1, keepdim=True)
        current = (centred * centred).sum(-1).argmax(dim=1)
        chosen = torch.empty(B, k, dtype=torch.long, device=P.device)
        nearest = torch.full((B, N), float("inf"), dtype=P.dtype, device=P.device)
        batch = torch.arange(B, device=P.device)
        for i in range(k):
            chosen[:, i] = current
            diff = P - P[batch, current].unsqueeze(1)
            nearest = torch.minimum(nearest, (diff * diff).sum(-1))
            current = nearest.argmax(dim=1)
    return chosen


def resample_cloud(points: np.ndarray, n: int, seed: int | None = 0) -> np.ndarray:
    """Indices that bring a cloud to exactly ``n`` points.

    A cloud of exactly ``n`` points is kept as it is (``arange(n)``). Larger clouds are reduced
    by FPS (deterministic, pose-independent). Smaller clouds keep every point and repeat points
    chosen in FPS order to fill up; no point is invented.
    """
    P = as_cloud(points)
    N = P.shape[0]
    if n < 1:
        raise ValueError(f"n must be positive, got {n}")
    if N == n:
        return np.arange(n, dtype=np.int64)
    if N > n:
        return farthest_point_sampling(P, n)
    order = farthest_point_sampling(P, N)
    reps = np.resize(order, n - N)
    return np.concatenate([np.arange(N), reps])
