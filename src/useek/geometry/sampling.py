"""Deterministic, rotation-invariant farthest point sampling (numpy and batched torch).

The first sample is the point farthest from the centroid, a choice that does not depend on the
pose of the cloud; each next sample is the point farthest from those already chosen (ties go to
the lowest index). Hence ``fps(R P + t) == fps(P)`` as index sets, up to floating-point ties.

One loop implements the rule: :func:`_fps_numpy` on one cloud (numpy: about 1 us per operation
against several for a torch loop on CPU) and :func:`_fps_torch` on a batch (other devices). The
squared distances are ``|x|^2 - 2 x.c + |c|^2`` (one matrix-vector product per step; exact
enough in float64). :func:`farthest_point_sampling_rows` also returns those distance rows
(from every chosen point to every point), which the student network reuses for its neighbour
searches. :func:`farthest_point_sampling` (one (N, 3) array) uses the compiled ``fpsample``
package when it is installed.
"""

from __future__ import annotations

import numpy as np
import torch

from useek.geometry.validation import as_cloud, check_count

try:  # optional compiled backend
    import fpsample as _fpsample
except ImportError:  # pragma: no cover - exercised where fpsample is not installed
    _fpsample = None

__all__ = [
    "extend_farthest_point_sampling",
    "farthest_point_sampling",
    "farthest_point_sampling_rows",
    "farthest_point_sampling_torch",
    "resample_cloud",
]


def _farthest_from_centroid(X: np.ndarray) -> np.ndarray:
    """(B,) index of the point of each (B, N, 3) cloud farthest from its centroid (the start)."""
    c = X - X.mean(axis=1, keepdims=True)
    return (c * c).sum(-1).argmax(axis=1)


def _fps_numpy(P: np.ndarray, k: int, first: int | np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
    """The FPS loop on one (N, 3) cloud: indices (k,), in selection order.

    ``first`` is the start index, or a sequence of seed indices taken in their order before the
    farthest points. ``rows`` (k, N), when given, receives the squared distance from each chosen
    point to every point.
    """
    P = np.ascontiguousarray(P)
    N = P.shape[0]
    seeds = np.atleast_1d(np.asarray(first, dtype=np.int64))
    sq = (P * P).sum(-1)
    P2 = -2.0 * P
    nearest = np.full(N, np.inf, dtype=P.dtype)
    scratch = np.empty(N, dtype=P.dtype) if rows is None else None
    chosen = np.empty(k, dtype=np.int64)
    cur = int(seeds[0])
    for i in range(k):
        chosen[i] = cur
        d = scratch if rows is None else rows[i]
        # |x - c|^2 = |x|^2 - 2 x.c + |c|^2: one matrix-vector product and two additions
        # (fewer numpy calls than the component-wise difference; np.matmul calls the same BLAS
        # product as np.dot at about half of its overhead)
        np.matmul(P2, P[cur], out=d)
        d += sq
        d += sq[cur]
        np.minimum(nearest, d, out=nearest)
        cur = int(seeds[i + 1]) if i + 1 < seeds.size else int(nearest.argmax())
    return chosen


def _fps_torch(X: torch.Tensor, m: int, with_rows: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The FPS loop vectorised over a (B, N, 3) batch (for non-CPU devices): ``(indices (B, m),
    rows (B, m, N) or None)``."""
    B, N, _ = X.shape
    planar = X.transpose(1, 2).contiguous()
    x, y, z = planar[:, 0], planar[:, 1], planar[:, 2]
    c = X - X.mean(dim=1, keepdim=True)
    current = (c * c).sum(-1).argmax(dim=1)
    chosen = torch.empty(B, m, dtype=torch.long, device=X.device)
    rows = torch.empty(B, m, N, dtype=X.dtype, device=X.device) if with_rows else None
    nearest = torch.full((B, N), float("inf"), dtype=X.dtype, device=X.device)
    batch = torch.arange(B, device=X.device)
    for i in range(m):
        chosen[:, i] = current
        dx = x - x[batch, current].unsqueeze(1)
        dy = y - y[batch, current].unsqueeze(1)
        dz = z - z[batch, current].unsqueeze(1)
        d = dx * dx + dy * dy + dz * dz
        if rows is not None:
            rows[:, i] = d
        nearest = torch.minimum(nearest, d)
        current = nearest.argmax(dim=1)
    return chosen, rows


def _fps_batch(X: torch.Tensor, m: int, with_rows: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
    if X.device.type != "cpu":
        return _fps_torch(X, m, with_rows)
    Xn = X.numpy()
    B, N, _ = Xn.shape
    first = _farthest_from_centroid(Xn)
    chosen = np.empty((B, m), dtype=np.int64)
    rows = np.empty((B, m, N), dtype=Xn.dtype) if with_rows else None
    for b in range(B):  # one cloud at a time: contiguous rows, no fancy indexing in the loop
        chosen[b] = _fps_numpy(Xn[b], m, int(first[b]), None if rows is None else rows[b])
    return torch.from_numpy(chosen), None if rows is None else torch.from_numpy(rows)


def _check_batch(points: torch.Tensor) -> None:
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points: expected shape (B, N, 3), got {tuple(points.shape)}")


def farthest_point_sampling_rows(points: torch.Tensor, m: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Deterministic FPS of (B, N, 3) clouds; returns ``(indices (B, m), sq_dists (B, m, N))``.

    The rule of :func:`farthest_point_sampling_torch`, computed in the dtype of ``points``, with
    the squared distance from every chosen point to every point. CPU tensors run the numpy loop,
    other devices the torch loop. No autograd. ``m`` is clamped to N.
    """
    _check_batch(points)
    m = min(int(m), points.shape[1])
    if m < 1:
        raise ValueError(f"FPS needs at least one sample and one point, got m={m}, N={points.shape[1]}")
    with torch.no_grad():
        idx, rows = _fps_batch(points.detach(), m, with_rows=True)
    assert rows is not None
    return idx, rows


def farthest_point_sampling_torch(points: torch.Tensor, k: int) -> torch.Tensor:
    """Batched FPS on a (B, N, 3) tensor; returns int64 indices (B, k). No autograd.

    Same rule as :func:`farthest_point_sampling`, vectorised over the batch and computed in
    float64 whatever the input dtype.
    """
    _check_batch(points)
    check_count(k, points.shape[1], "FPS samples")
    with torch.no_grad():
        idx, _ = _fps_batch(points.detach().to(torch.float64), int(k), with_rows=False)
    return idx.to(points.device)


def farthest_point_sampling(points: np.ndarray, k: int) -> np.ndarray:
    """Indices (k,) of ``k`` farthest-point samples of an (N, 3) cloud, in selection order.

    Uses the compiled ``fpsample`` package when it is installed (about 3x faster) and the numpy
    loop otherwise; both apply the same rule from the same start.

    Example:
        >>> import numpy as np
        >>> line = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.9, 0, 0], [1.0, 0, 0]])
        >>> sorted(farthest_point_sampling(line, 3).tolist())  # both ends, then the farthest from them
        [0, 2, 4]

    Raises:
        ValueError: invalid cloud or ``k`` not in ``1..N``.
    """
    P = as_cloud(points)
    check_count(k, P.shape[0], "FPS samples")
    first = int(_farthest_from_centroid(P[None])[0])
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
    return _fps_numpy(P, k, seeds)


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
