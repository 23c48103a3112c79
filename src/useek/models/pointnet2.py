"""PointNet++ MSG segmentation encoder in pure PyTorch (no compiled extensions), fast on CPU.

Structure (Qi et al. 2017, multi-scale grouping):

* set-abstraction levels: FPS centres (:func:`~useek.geometry.sampling.farthest_point_sampling_torch`,
  deterministic and pose-independent), for each scale the neighbours of every centre inside a
  ball, a shared MLP on ``[relative xyz, neighbour features]`` and a max-pool over the
  neighbours; the scales' features are concatenated;
* a global feature: max over the centres of the last level;
* feature propagation back to every input point: inverse-distance interpolation from the 3
  nearest centres of the coarser level, concatenation with the finer level's features (skip) and
  a unit MLP.

Ball query: the ``k`` nearest points of a centre (one ``torch.topk`` over squared distances, no
full sort), those farther than the radius replaced by the nearest point, which is the centre
itself. This keeps the nearest points of a crowded ball instead of the reference code's
first-by-index subset, and is therefore deterministic and independent of the point order and the
pose. Both scales of a level share one ``topk``.

Shared MLPs are written as ``Linear`` (no bias) + ``BatchNorm1d`` + ``ReLU`` applied to the
channel-last rows of the grouped tensor. This is exactly a ``Conv2d`` 1x1 + ``BatchNorm2d`` +
``ReLU`` on the channel-first tensor (batch-norm statistics over batch, centres and neighbours),
but avoids the layout change and measured 1.7x faster on CPU (forward + backward).

Two exact rewrites cut the CPU cost (``forward_reference`` is the textbook version, and the tests
check both agree): the first Linear of a set-abstraction MLP acts on ``[(x_j - c)/r, f_j]``, so it
is applied once per source point and the product gathered, instead of once per (centre,
neighbour) row; likewise feature propagation projects the coarse features before interpolating.
Max-pooling uses ``max(dim).values``, whose backward is a scatter (3x cheaper than ``amax``'s).

All neighbour structure (FPS centres, ball groups, 3-NN interpolation indices) depends only on
pairwise distances, so it is the same for a cloud in any pose; :meth:`PointNet2.compute_indices`
returns it as a :class:`PointNet2Indices` that can be cached per cloud and passed to
:meth:`PointNet2.forward`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from useek.geometry.neighbors import gather, smallest, square_distances
from useek.geometry.sampling import farthest_point_sampling_torch
from useek.models.config import PointNet2Config, SetAbstractionConfig
from useek.models.encoder import PointEncoder
from useek.models.indices import BatchedIndices

#: The batched gather of :mod:`useek.geometry.neighbors` (its name in this module's API).
gather_points = gather

__all__ = [
    "PointNet2",
    "PointNet2Config",
    "PointNet2Indices",
    "PointNet2Output",
    "SafeBatchNorm1d",
    "SharedMLP",
    "SetAbstractionConfig",
    "compute_indices",
    "gather_points",
    "square_distances",
]


# ----------------------------------------------------------------------------------------------
# Building blocks
# ----------------------------------------------------------------------------------------------


class SafeBatchNorm1d(nn.BatchNorm1d):
    """``BatchNorm1d`` that accepts a single row in training mode.

    Batch statistics of one value per channel do not exist (``nn.BatchNorm1d`` raises). When
    training with fewer than two rows, this layer normalises with its running statistics for
    that call and leaves them unchanged (as in eval mode); otherwise it is ``BatchNorm1d``. In
    this model that happens only in the activation MLP on the global feature with a batch of one
    cloud; the encoder's layers always see many rows (centres x neighbours).
    """

    def forward(self, x: Tensor) -> Tensor:
        if self.training and x.shape[0] < 2 and self.running_mean is not None:
            return F.batch_norm(x, self.running_mean, self.running_var, self.weight, self.bias, False, 0.0, self.eps)
        return super().forward(x)


class SharedMLP(nn.Module):
    """Per-row MLP on channel-last tensors (..., C_in) -> (..., C_out).

    Each layer is Linear (no bias: batch norm follows) + :class:`SafeBatchNorm1d` + ReLU, with
    batch-norm statistics over every leading dimension, i.e. a Conv 1x1 + BatchNorm + ReLU stack.
    :meth:`forward_tail` runs the network from the output of the first Linear, for callers that
    compute that product more cheaply themselves (see :class:`PointNet2`).
    """

    def __init__(self, in_channels: int, widths: Sequence[int]):
        super().__init__()
        self.in_channels = int(in_channels)
        self.out_channels = int(widths[-1])
        self.linears = nn.ModuleList()
        self.norms = nn.ModuleList()
        c = self.in_channels
        for w in widths:
            self.linears.append(nn.Linear(c, int(w), bias=False))
            self.norms.append(SafeBatchNorm1d(int(w)))
            c = int(w)

    @property
    def first_weight(self) -> Tensor:
        """Weight (W_0, C_in) of the first Linear."""
        return self.linears[0].weight

    def forward_tail(self, h0: Tensor) -> Tensor:
        """The MLP applied to ``h0`` = first Linear's output (..., W_0)."""
        lead = h0.shape[:-1]
        y = h0.reshape(-1, h0.shape[-1])
        for i, (lin, bn) in enumerate(zip(self.linears, self.norms)):
            if i > 0:
                y = lin(y)
            y = F.relu(bn(y), inplace=True)
        return y.view(*lead, self.out_channels)

    def forward(self, x: Tensor) -> Tensor:
        return self.forward_tail(self.linears[0](x))


# ----------------------------------------------------------------------------------------------
# Neighbour structure
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PointNet2Indices(BatchedIndices):
    """Precomputed neighbour structure of a batch of clouds for one :class:`PointNet2Config`.

    Attributes:
        centres: per level, (B, M_l) indices of the FPS centres into the previous level's points
            (the input cloud for level 0).
        groups: per level, per scale, (B, M_l, k_s) neighbour indices into the previous level's
            points (ball query, padded with the nearest point).
        interp: per level, (B, N_{l-1}, 3) indices of the 3 nearest centres of level l for every
            point of the previous level (used by feature propagation).
    """

    centres: tuple[Tensor, ...]
    groups: tuple[tuple[Tensor, ...], ...]
    interp: tuple[Tensor, ...]

    def _map(self, fn) -> PointNet2Indices:
        return PointNet2Indices(
            centres=tuple(fn(t) for t in self.centres),
            groups=tuple(tuple(fn(t) for t in g) for g in self.groups),
            interp=tuple(fn(t) for t in self.interp),
        )

    @staticmethod
    def cat(items: Sequence[PointNet2Indices]) -> PointNet2Indices:
        """Concatenate along the batch (e.g. per-cloud cached indices into a training batch)."""
        if not items:
            raise ValueError("PointNet2Indices.cat: nothing to concatenate")
        first = items[0]
        return PointNet2Indices(
            centres=tuple(torch.cat([it.centres[i] for it in items]) for i in range(len(first.centres))),
            groups=tuple(
                tuple(torch.cat([it.groups[i][s] for it in items]) for s in range(len(first.groups[i])))
                for i in range(len(first.groups))
            ),
            interp=tuple(torch.cat([it.interp[i] for it in items]) for i in range(len(first.interp))),
        )


def _ball_groups(d2_sorted: Tensor, idx_sorted: Tensor, level: SetAbstractionConfig) -> tuple[Tensor, ...]:
    groups = []
    nearest = idx_sorted[..., :1]
    available = idx_sorted.shape[-1]
    for radius, k in zip(level.radii, level.samples):
        kk = min(k, available)
        idx = torch.where(d2_sorted[..., :kk] <= radius * radius, idx_sorted[..., :kk], nearest)
        if kk < k:  # fewer points than samples: pad with the nearest one
            idx = torch.cat([idx, nearest.expand(*nearest.shape[:-1], k - kk)], dim=-1)
        groups.append(idx.contiguous())
    return tuple(groups)


def compute_indices(points: Tensor, config: PointNet2Config) -> PointNet2Indices:
    """FPS centres, ball groups and interpolation indices of ``points`` (B, N, 3). No autograd."""
    _check_points(points, config)
    centres, groups, interp = [], [], []
    with torch.no_grad():
        xyz = points.detach()
        for level in config.levels:
            c_idx = farthest_point_sampling_torch(xyz, level.centres)
            c_xyz = gather_points(xyz, c_idx)
            d2 = square_distances(c_xyz, xyz)  # (B, M, N)
            d_sorted, i_sorted = smallest(d2, max(level.samples))
            centres.append(c_idx)
            groups.append(_ball_groups(d_sorted, i_sorted, level))
            interp.append(smallest(d2.transpose(1, 2), 3).indices.contiguous())
            xyz = c_xyz
    return PointNet2Indices(tuple(centres), tuple(groups), tuple(interp))


def _check_points(points: Tensor, config: PointNet2Config) -> None:
    if not isinstance(points, Tensor) or points.ndim != 3 or points.shape[-1] != 3:
        shape = tuple(points.shape) if isinstance(points, Tensor) else type(points).__name__
        raise ValueError(f"points: expected a (B, N, 3) tensor, got {shape}")
    if not points.is_floating_point():
        raise ValueError(f"points: expected a floating-point tensor, got {points.dtype}")
    if points.shape[1] < config.levels[0].centres:
        raise ValueError(
            f"points: {points.shape[1]} points per cloud, fewer than the {config.levels[0].centres} "
            "centres of the first set-abstraction level"
        )


# ----------------------------------------------------------------------------------------------
# Network
# ----------------------------------------------------------------------------------------------


class PointNet2Output(NamedTuple):
    """``point_features`` (B, N, C) for every input point and ``global_features`` (B, G)."""

    point_features: Tensor
    global_features: Tensor


class PointNet2(PointEncoder):
    """PointNet++ MSG segmentation encoder: (B, N, 3) -> per-point (B, N, C) and global (B, G).

    ``C = config.point_channels``, ``G = config.global_channels``. Input clouds are expected in
    the unit-sphere frame (radii are in those units). Works for any N >= the first level's
    centre count; the sizes are designed for ``config.num_points``.
    """

    indices_function = staticmethod(compute_indices)  # compute_indices(points)

    def __init__(self, config: PointNet2Config | None = None):
        super().__init__()
        self.config = config if config is not None else PointNet2Config()
        cfg = self.config
        self.sa = nn.ModuleList()
        in_ch = 0
        level_channels = [3 if cfg.xyz_skip else 0]
        for level in cfg.levels:
            self.sa.append(nn.ModuleList(SharedMLP(3 + in_ch, widths) for widths in level.mlps))
            in_ch = level.out_channels
            level_channels.append(in_ch)
        self.fp = nn.ModuleList()
        coarse = level_channels[-1]
        for step, widths in enumerate(cfg.fp_mlps):
            fine = level_channels[len(cfg.levels) - 1 - step]
            self.fp.append(SharedMLP(coarse + fine, widths))
            coarse = widths[-1]


    def forward(self, points: Tensor, indices: PointNet2Indices | None = None) -> PointNet2Output:
        """Encode ``points`` (B, N, 3); ``indices`` (from :meth:`compute_indices`) are computed when None."""
        cfg = self.config
        if indices is None:
            indices = compute_indices(points, cfg)
        else:
            _check_points(points, cfg)
            if indices.batch_size != points.shape[0] or len(indices.centres) != len(cfg.levels):
                raise ValueError("indices do not match the batch or the encoder config")
        xyz_levels = [points]
        feat_levels: list[Tensor | None] = [points if cfg.xyz_skip else None]
        xyz, feats = points, None
        for li, (level, mlps) in enumerate(zip(cfg.levels, self.sa)):
            c_xyz = gather_points(xyz, indices.centres[li])
            scales = []
            for radius, idx, mlp in zip(level.radii, indices.groups[li], mlps):
                # First layer on [rel_xyz, f_j] with rel_xyz = (x_j - c) / r, computed as
                # (x_j W_x' + f_j W_f) gathered at j, minus c W_x': one product per source point
                # instead of per (centre, neighbour), and a narrower gather.
                w0 = mlp.first_weight
                w_xyz = w0[:, :3] * (1.0 / radius) if cfg.normalize_offsets else w0[:, :3]
                source = F.linear(xyz, w_xyz)
                if feats is not None:
                    source = source + F.linear(feats, w0[:, 3:])
                h0 = gather_points(source, idx) - F.linear(c_xyz, w_xyz).unsqueeze(2)  # (B, M, k, W0)
                scales.append(mlp.forward_tail(h0).max(dim=2).values)
            feats = torch.cat(scales, dim=-1) if len(scales) > 1 else scales[0]
            xyz = c_xyz
            xyz_levels.append(xyz)
            feat_levels.append(feats)
        global_features = feats.max(dim=1).values
        L = len(cfg.levels)
        for step, mlp in enumerate(self.fp):
            fine = L - 1 - step  # propagate level fine+1 -> fine
            target, source = xyz_levels[fine], xyz_levels[fine + 1]
            nn_idx = indices.interp[fine]
            dist = (target.unsqueeze(2) - gather_points(source, nn_idx)).norm(dim=-1)  # (B, Nt, 3)
            w = 1.0 / (dist + 1e-8)
            w = w / w.sum(dim=-1, keepdim=True)
            # First layer on [interpolated f, skip]: interpolation is linear, so project the
            # coarse features first and interpolate W_0-wide rows.
            w0 = mlp.first_weight
            c_coarse = feats.shape[-1]
            h0 = (gather_points(F.linear(feats, w0[:, :c_coarse]), nn_idx) * w.unsqueeze(-1)).sum(dim=2)
            skip = feat_levels[fine]
            if skip is not None:
                h0 = h0 + F.linear(skip, w0[:, c_coarse:])
            feats = mlp.forward_tail(h0)
        return PointNet2Output(feats, global_features)

    def forward_reference(self, points: Tensor, indices: PointNet2Indices | None = None) -> PointNet2Output:
        """Same function as :meth:`forward`, written the textbook way (gather, concatenate, MLP).

        Slower; kept as the executable specification that the tests compare :meth:`forward` to.
        """
        cfg = self.config
        if indices is None:
            indices = compute_indices(points, cfg)
        xyz_levels = [points]
        feat_levels: list[Tensor | None] = [points if cfg.xyz_skip else None]
        xyz, feats = points, None
        for li, (level, mlps) in enumerate(zip(cfg.levels, self.sa)):
            c_xyz = gather_points(xyz, indices.centres[li])
            scales = []
            for radius, idx, mlp in zip(level.radii, indices.groups[li], mlps):
                rel = gather_points(xyz, idx) - c_xyz.unsqueeze(2)
                if cfg.normalize_offsets:
                    rel = rel / radius
                grouped = rel if feats is None else torch.cat([rel, gather_points(feats, idx)], dim=-1)
                scales.append(mlp(grouped).amax(dim=2))
            feats = torch.cat(scales, dim=-1)
            xyz = c_xyz
            xyz_levels.append(xyz)
            feat_levels.append(feats)
        global_features = feats.amax(dim=1)
        L = len(cfg.levels)
        for step, mlp in enumerate(self.fp):
            fine = L - 1 - step
            target, source = xyz_levels[fine], xyz_levels[fine + 1]
            nn_idx = indices.interp[fine]
            dist = (target.unsqueeze(2) - gather_points(source, nn_idx)).norm(dim=-1)
            w = 1.0 / (dist + 1e-8)
            w = w / w.sum(dim=-1, keepdim=True)
            up = (gather_points(feats, nn_idx) * w.unsqueeze(-1)).sum(dim=2)
            skip = feat_levels[fine]
            feats = mlp(up if skip is None else torch.cat([up, skip], dim=-1))
        return PointNet2Output(feats, global_features)
