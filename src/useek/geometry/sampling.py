"""Deterministic, rotation-invariant farthest point sampling (numpy and batched torch).

The first sample is the point farthest from the centroid, a choice that does not depend on the
pose of the cloud; each next sample is the point farthest from those already chosen (ties go to
the lowest index). Hence ``fps(R P + t) == fps(P)`` as index sets, up to floating-point ties.
"""

from __future__ import annotations

import numpy as np
import torch

from useek.geometry.validation import as_cloud, check_count


def farthest_point_sampling(points: np.ndarray, k: int) -> np.ndarray:
    """Indices (k,) of ``k`` farthest-point samples of an (N, 3) cloud, in selection order.

    Raises:
        ValueError: invalid cloud or ``k`` not in ``1..N``.
    """
    P = as_cloud(points)
    check_count(k, P.shape[0], "FPS samples")
    first = int(np.argmax(np.einsum("ij,ij->i", P - P.mean(0), P - P.mean(0))))
    chosen = np.empty(k, dtype=np.int64)
    chosen[0] = first
    diff = P - P[first]
    nearest = np.einsum("ij,ij->i", diff, diff)
    for i in range(1, k):
        nxt = int(np.argmax(nearest))
        chosen[i] = nxt
        diff = P - P[nxt]
        np.minimum(nearest, np.einsum("ij,ij->i", diff, diff), out=nearest)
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

    Larger clouds are reduced by FPS (deterministic, pose-independent). Smaller clouds keep every
    point and repeat points chosen by FPS order to fill up; they are not invented.
    """
    P = as_cloud(points)
    N = P.shape[0]
    if n < 1:
        raise ValueError(f"n must be positive, got {n}")
    if N >= n:
        return farthest_point_sampling(P, n)
    order = farthest_point_sampling(P, N)
    reps = np.resize(order, n - N)
    return np.concatenate([np.arange(N), reps])
