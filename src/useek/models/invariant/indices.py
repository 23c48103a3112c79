"""Neighbour structure of the student network: FPS centres per level and sorted neighbour lists
(:class:`InvariantIndices`), computed once per shape by :func:`compute_invariant_indices`.

They depend only on pairwise distances, so they are the same for a cloud in any pose. FPS comes
from :func:`useek.geometry.sampling.farthest_point_sampling_rows`, whose distance rows are the
reference for each level's k nearest points of the level below; the k nearest come from
:func:`useek.geometry.neighbors.knn_indices` (a KD-tree on CPU, with the brute force's result).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from useek.geometry.neighbors import gather, knn_indices, knn_to_centres
from useek.geometry.sampling import farthest_point_sampling_rows
from useek.models.indices import BatchedIndices
from useek.models.invariant.config import INTERP_NEIGHBORS, InvariantNetConfig
from useek.models.invariant.geometry import normalize_clouds

__all__ = ["InvariantIndices", "compute_invariant_indices"]


def _key(query_level: int, source_level: int) -> str:
    return f"q{query_level}s{source_level}"


@dataclass(frozen=True)
class InvariantIndices(BatchedIndices):
    """Neighbour structure of a batch of clouds for one :class:`InvariantNetConfig`.

    Attributes:
        centres: per level ``l >= 1``, (B, M_l) indices of its FPS centres among the points of
            level ``l - 1`` (level 0 = the input cloud).
        neighbors: ``"q{a}s{b}"`` -> (B, N_a, k) indices of the k nearest level-``b`` points of
            every level-``a`` point, sorted by distance (k = the most any layer reads, including
            the first point outside each neighbourhood).
    """

    centres: tuple[Tensor, ...]
    neighbors: dict[str, Tensor]

    def _map(self, fn) -> InvariantIndices:
        return InvariantIndices(tuple(fn(t) for t in self.centres), {k: fn(v) for k, v in self.neighbors.items()})

    @staticmethod
    def cat(items: Sequence[InvariantIndices]) -> InvariantIndices:
        """Concatenate along the batch (e.g. per-shape cached indices into a training batch)."""
        if not items:
            raise ValueError("InvariantIndices.cat: nothing to concatenate")
        first = items[0]
        if any(len(it.centres) != len(first.centres) or set(it.neighbors) != set(first.neighbors) for it in items):
            raise ValueError("InvariantIndices.cat: items come from different configs")
        return InvariantIndices(
            tuple(torch.cat([it.centres[i] for it in items]) for i in range(len(first.centres))),
            {k: torch.cat([it.neighbors[k] for it in items]) for k in first.neighbors},
        )


def _level_sizes(num_points: int, config: InvariantNetConfig) -> list[int]:
    sizes = [num_points]
    for lv in config.levels:
        sizes.append(min(lv.centres, sizes[-1]))
    return sizes


def _required_spans(config: InvariantNetConfig) -> dict[tuple[int, int], int]:
    """(query level, source level) -> sorted neighbours needed (0 = all points, no search)."""
    need: dict[tuple[int, int], int] = {}

    def add(q: int, s: int, span: int) -> None:
        if span == 0:
            return
        need[(q, s)] = max(need.get((q, s), 0), span)

    for c in config.input_convs:
        add(0, 0, c.span)
    for li, lv in enumerate(config.levels, start=1):
        add(li, li - 1, lv.down.span)
        for c in lv.convs:
            add(li, li, c.span)
    for depth, up in enumerate(config.ups):
        coarse = len(config.levels) - depth
        fine = coarse - 1
        add(fine, coarse, INTERP_NEIGHBORS + 1)
        if up.conv is not None:
            add(fine, coarse, up.conv.span)
        for c in up.convs:
            add(fine, fine, c.span)
    return need



def _check_points(points: Tensor) -> None:
    if not isinstance(points, Tensor) or points.ndim != 3 or points.shape[-1] != 3:
        shape = tuple(points.shape) if isinstance(points, Tensor) else type(points).__name__
        raise ValueError(f"points: expected a (B, N, 3) tensor, got {shape}")
    if not points.is_floating_point():
        raise ValueError(f"points: expected a floating-point tensor, got {points.dtype}")
    if points.shape[0] < 1 or points.shape[1] < 1:
        raise ValueError(f"points: needs at least one cloud and one point, got {tuple(points.shape)}")
    if not bool(torch.isfinite(points.detach()).all()):
        raise ValueError("points: contains NaN or infinite coordinates")


def _compute_from_normalized(X: Tensor, config: InvariantNetConfig) -> InvariantIndices:
    need = _required_spans(config)
    xyz = [X]
    rows: dict[int, Tensor] = {}  # level l -> (B, M_l, N_{l-1}) squared distances to level l-1
    centres = []
    for li, lv in enumerate(config.levels, start=1):
        idx, d = farthest_point_sampling_rows(xyz[-1], lv.centres)
        idx, d = idx.to(X.device), d.to(X.device)
        centres.append(idx)
        rows[li] = d
        xyz.append(gather(xyz[-1], idx))
    neighbors: dict[str, Tensor] = {}
    for (q, s), span in sorted(need.items(), key=lambda item: (item[0][0] < item[0][1], item[0])):
        if q == s - 1:  # a level's points to the centres of the next: those centres' lists anchor them
            found = knn_to_centres(xyz[q], xyz[s], rows[s], neighbors[_key(s, q)], span, neighbors.get(_key(s, s)))
        else:  # the FPS distance rows are the reference distances of a level to the one below
            found = knn_indices(xyz[q], xyz[s], span, rows[q] if q == s + 1 else None)
        neighbors[_key(q, s)] = found.contiguous()
    return InvariantIndices(tuple(centres), neighbors)


def compute_invariant_indices(points: Tensor, config: InvariantNetConfig) -> InvariantIndices:
    """FPS centres and sorted neighbour lists of (B, N, 3) clouds for ``config``. No autograd.

    They depend only on the clouds' shapes (pairwise distances): compute them once per shape and
    reuse them for every pose.
    """
    _check_points(points)
    with torch.no_grad():
        X = normalize_clouds(points.detach(), getattr(torch, config.geometry_dtype))
        return _compute_from_normalized(X, config)


def _check_indices(ind: InvariantIndices, B: int, sizes: list[int], config: InvariantNetConfig) -> None:
    if not isinstance(ind, InvariantIndices):
        raise ValueError(f"indices: expected InvariantIndices, got {type(ind).__name__}")
    if len(ind.centres) != len(config.levels):
        raise ValueError(f"indices: {len(ind.centres)} levels of centres, the config has {len(config.levels)}")
    for li, c in enumerate(ind.centres, start=1):
        if tuple(c.shape) != (B, sizes[li]):
            raise ValueError(f"indices: level {li} centres have shape {tuple(c.shape)}, expected {(B, sizes[li])}")
    for (q, s), span in _required_spans(config).items():
        t = ind.neighbors.get(_key(q, s))
        want = (B, sizes[q], min(span, sizes[s]))
        if t is None or tuple(t.shape) != want:
            got = None if t is None else tuple(t.shape)
            raise ValueError(f"indices: neighbours {_key(q, s)} have shape {got}, expected {want}")
