"""Non-maximum suppression for keypoint selection on a point cloud."""

from __future__ import annotations

import numpy as np

from useek.geometry.validation import as_cloud


def greedy_channel_nms(points: np.ndarray, scores: np.ndarray, radius: float) -> np.ndarray:
    """Pick one point per channel from per-point channel scores, suppressing near duplicates.

    Repeatedly take the global best (point, channel) pair among live channels and live points,
    assign that point to that channel, then retire the channel and suppress every point within
    ``radius`` of the chosen one for all channels. A channel left without live points takes its
    own argmax over all points.

    Args:
        points: (N, 3) cloud.
        scores: (N, K) per-point channel scores (higher is better).
        radius: suppression radius in the units of ``points`` (0 disables suppression).

    Returns:
        int64 indices (K,): the chosen point of each channel.
    """
    P = as_cloud(points)
    S = np.asarray(scores, dtype=np.float64)
    if S.ndim != 2 or S.shape[0] != P.shape[0]:
        raise ValueError(f"scores: expected shape ({P.shape[0]}, K), got {tuple(S.shape)}")
    if not np.isfinite(S).all():
        raise ValueError("scores: contain NaN or infinite values")
    if radius < 0 or not np.isfinite(radius):
        raise ValueError(f"radius must be finite and >= 0, got {radius!r}")
    N, K = S.shape
    chosen = np.full(K, -1, dtype=np.int64)
    live_points = np.ones(N, dtype=bool)
    live_channels = np.ones(K, dtype=bool)
    r2 = radius * radius
    for _ in range(K):
        if not live_points.any():
            break
        masked = np.where(live_points[:, None] & live_channels[None, :], S, -np.inf)
        flat = int(np.argmax(masked))
        p, c = divmod(flat, K)
        chosen[c] = p
        live_channels[c] = False
        d2 = ((P - P[p]) ** 2).sum(axis=1)
        live_points &= d2 > r2
    for c in np.flatnonzero(chosen < 0):
        chosen[c] = int(np.argmax(S[:, c]))
    return chosen


def point_nms(points: np.ndarray, scores: np.ndarray, radius: float, max_keep: int | None = None) -> np.ndarray:
    """Classic point-set NMS: keep the best point, drop its neighbours within ``radius``, repeat.

    Returns the kept indices in decreasing score order (at most ``max_keep``).
    """
    P = as_cloud(points)
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    if s.shape[0] != P.shape[0]:
        raise ValueError(f"scores: expected {P.shape[0]} values, got {s.shape[0]}")
    if not np.isfinite(s).all():
        raise ValueError("scores: contain NaN or infinite values")
    order = np.argsort(-s, kind="stable")
    alive = np.ones(P.shape[0], dtype=bool)
    kept: list[int] = []
    r2 = radius * radius
    for i in order:
        if not alive[i]:
            continue
        kept.append(int(i))
        if max_keep is not None and len(kept) >= max_keep:
            break
        alive &= ((P - P[i]) ** 2).sum(axis=1) > r2
    return np.asarray(kept, dtype=np.int64)
