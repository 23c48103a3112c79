"""The student network :class:`InvariantNet` and :class:`ForwardGeometry`, the geometry of one
forward pass (normalised levels, pair scalars and neighbour weights, shared by the layers that
read the same neighbourhood)."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor, nn

from useek.geometry.neighbors import gather
from useek.models.encoder import PointEncoder
from useek.models.invariant.config import INTERP_NEIGHBORS, InvariantConvConfig, InvariantNetConfig
from useek.models.invariant.geometry import _safe_norm, _sq, _sub, neighbor_weights, normalize_clouds, pair_invariants
from useek.models.invariant.indices import (
    InvariantIndices,
    _check_indices,
    _check_points,
    _compute_from_normalized,
    _key,
    _level_sizes,
    compute_invariant_indices,
)
from useek.models.invariant.layers import InvariantConv, _UnitMLP, interpolate

__all__ = ["ForwardGeometry", "InvariantNet", "Neighbourhood"]


class Neighbourhood(NamedTuple):
    """What a convolution from source level ``s`` to query level ``q`` reads.

    Attributes:
        geo: (B, Q, k, G) pair scalars (in the layers' dtype).
        index: (B, Q, k) neighbour indices into the source level, or None for every source point.
        neighbours: (B, Q, k, 3) neighbour xyz (geometry dtype).
        weights: (B, Q, k) normalised tapered weights, or None for uniform ones (1/k).
    """

    geo: Tensor
    index: Tensor | None
    neighbours: Tensor
    weights: Tensor | None


class ForwardGeometry:
    """The geometry of one forward pass of :class:`InvariantNet` over (B, N, 3) clouds.

    ``xyz[l]`` holds the normalised points of level ``l`` (0 = the input cloud, in the geometry
    dtype; differentiable with respect to the input points). :meth:`neighbourhood` builds the
    pair scalars and weights of a (query level, source level, neighbour count) once and caches
    them for every layer reading the same neighbourhood. Build it with :meth:`build`.
    """

    def __init__(self, xyz: list[Tensor], indices: InvariantIndices, config: InvariantNetConfig, layer_dtype: torch.dtype):
        self.xyz = xyz
        self.indices = indices
        self.config = config
        self.layer_dtype = layer_dtype
        self.sizes = [int(x.shape[1]) for x in xyz]
        self._cache: dict[tuple[int, int, int], Neighbourhood] = {}

    @classmethod
    def build(
        cls, points: Tensor, config: InvariantNetConfig, layer_dtype: torch.dtype, indices: InvariantIndices | None = None
    ) -> ForwardGeometry:
        """Normalise ``points``, compute (or check) the neighbour indices and gather each level."""
        _check_points(points)
        B, N, _ = points.shape
        sizes = _level_sizes(N, config)
        X = normalize_clouds(points, getattr(torch, config.geometry_dtype))
        if indices is None:
            with torch.no_grad():
                indices = _compute_from_normalized(X.detach(), config)
        else:
            _check_indices(indices, B, sizes, config)
            indices = indices.to(points.device)
        xyz = [X]
        for c in indices.centres:
            xyz.append(gather(xyz[-1], c))
        return cls(xyz, indices, config, layer_dtype)

    def input_features(self) -> Tensor:
        """(B, N, 2) invariant input features ``[1, |p|]`` (layer dtype)."""
        X = self.xyz[0]
        norm0 = _safe_norm(_sq(X.unbind(-1)), self.config.eps).to(self.layer_dtype)
        return torch.stack([torch.ones_like(norm0), norm0], dim=-1)

    def neighbourhood(self, q: int, s: int, spec: InvariantConvConfig) -> Neighbourhood:
        """Pair scalars, indices, neighbour xyz and weights for a convolution ``spec`` from
        level ``s`` to level ``q`` (cached per ``(q, s, spec.neighbors)``)."""
        key = (q, s, spec.neighbors)
        if key not in self._cache:
            self._cache[key] = self._neighbourhood(q, s, spec.neighbors)
        return self._cache[key]

    def _neighbourhood(self, q: int, s: int, neighbors: int) -> Neighbourhood:
        cfg, xyz, ns = self.config, self.xyz, self.sizes[s]
        w = None
        if neighbors == 0:  # every source point
            idx = None
            r = xyz[s].unsqueeze(1).expand(-1, self.sizes[q], -1, -1)
            scale = 1.0
        elif neighbors >= ns:  # every source point, via the sorted list
            idx = self.indices.neighbors[_key(q, s)][..., :ns]
            r = gather(xyz[s], idx)
            scale = 1.0
        else:
            k = neighbors
            idx_all = self.indices.neighbors[_key(q, s)][..., : k + 1]
            r_all = gather(xyz[s], idx_all)
            scale = math.sqrt(k / ns)
            offsets = _sub(r_all.unbind(-1), xyz[q].unsqueeze(2).unbind(-1))
            dist = _safe_norm(_sq(offsets), cfg.eps * scale)
            w = neighbor_weights(dist, cfg.taper, cfg.eps * scale)
            idx, r = idx_all[..., :k], r_all[..., :k, :]
        geo = pair_invariants(xyz[q], r, scale, cfg.eps, cfg.chiral, self.layer_dtype, w, cfg.local_eps)
        wn = None if w is None else (w / w.sum(-1, keepdim=True)).to(self.layer_dtype)
        return Neighbourhood(geo, idx, r, wn)

    def conv(self, module: InvariantConv, q: int, s: int, feats: Tensor) -> Tensor:
        """``module`` applied from level ``s`` (features ``feats``) to level ``q``."""
        nb = self.neighbourhood(q, s, module.spec)
        anchor_geometry = (self.xyz[q], nb.neighbours, self.xyz[s], self.config.eps) if module.anchor is not None else None
        return module(nb.geo, feats, nb.index, nb.weights, anchor_geometry)

    def interpolate(self, coarse_feats: Tensor, fine: int, coarse: int) -> Tensor:
        """Features of level ``coarse`` interpolated onto the points of level ``fine``."""
        near = self.indices.neighbors[_key(fine, coarse)][..., : INTERP_NEIGHBORS + 1]
        return interpolate(coarse_feats, self.xyz[fine], self.xyz[coarse], near, self.config.eps, self.config.taper)


class InvariantNet(PointEncoder):
    """SE(3)-invariant per-point K-channel classifier (the student); see the module docstring.

    ``forward(points, indices=None) -> logits (B, N, K)``;
    ``encode(points, indices=None) -> (point_features (B, N, C), global_feature (B, G))``.
    """

    INPUT_CHANNELS = 2  # [1, |p|]
    indices_function = staticmethod(compute_invariant_indices)  # compute_indices(points)

    def __init__(self, config: InvariantNetConfig | None = None):
        super().__init__()
        self.config = config or InvariantNetConfig()
        cfg = self.config
        G = cfg.num_geometric_features
        c = self.INPUT_CHANNELS
        self.input_convs = nn.ModuleList()
        for spec in cfg.input_convs:
            self.input_convs.append(InvariantConv(c, spec, G, cfg.chiral))
            c = spec.out_channels
        skip = [c]
        self.downs = nn.ModuleList()
        self.level_convs = nn.ModuleList()
        for lv in cfg.levels:
            self.downs.append(InvariantConv(c, lv.down, G, cfg.chiral))
            c = lv.down.out_channels
            convs = nn.ModuleList()
            for spec in lv.convs:
                convs.append(InvariantConv(c, spec, G, cfg.chiral))
                c = spec.out_channels
            self.level_convs.append(convs)
            skip.append(c)
        self.up_convs = nn.ModuleList()
        self.up_mlps = nn.ModuleList()
        self.up_level_convs = nn.ModuleList()
        for depth, up in enumerate(cfg.ups):
            fine = len(cfg.levels) - depth - 1
            conv = InvariantConv(c, up.conv, G, cfg.chiral) if up.conv is not None else nn.Identity()
            width = c + skip[fine] + (up.conv.out_channels if up.conv is not None else 0)
            self.up_convs.append(conv)
            mlp = _UnitMLP(width, up.mlp)
            self.up_mlps.append(mlp)
            c = mlp.out_channels
            convs = nn.ModuleList()
            for spec in up.convs:
                convs.append(InvariantConv(c, spec, G, cfg.chiral))
                c = spec.out_channels
            self.up_level_convs.append(convs)
        self.head_mlp = _UnitMLP(c, cfg.head)
        self.head_out = nn.Linear(self.head_mlp.out_channels, cfg.num_keypoints)

    # -- properties -----------------------------------------------------------------------------

    @property
    def num_keypoints(self) -> int:
        return self.config.num_keypoints

    # -- forward --------------------------------------------------------------------------------

    def encode(self, points: Tensor, indices: InvariantIndices | None = None) -> tuple[Tensor, Tensor]:
        """Per-point features (B, N, C) and the global feature (B, G) (max and mean over the
        coarsest level)."""
        point_feats, global_feat = self._run(points, indices)
        return point_feats, global_feat

    def forward(self, points: Tensor, indices: InvariantIndices | None = None) -> Tensor:
        """Per-point logits (B, N, K)."""
        point_feats, _ = self._run(points, indices)
        return self.head_out(self.head_mlp(point_feats))

    def _run(self, points: Tensor, indices: InvariantIndices | None) -> tuple[Tensor, Tensor]:
        g = ForwardGeometry.build(points, self.config, self.head_out.weight.dtype, indices)
        f = g.input_features()
        for m in self.input_convs:
            f = g.conv(m, 0, 0, f)
        skips = [f]
        for li, (down, convs) in enumerate(zip(self.downs, self.level_convs), start=1):
            f = g.conv(down, li, li - 1, f)
            for m in convs:
                f = g.conv(m, li, li, f)
            skips.append(f)
        global_feat = torch.cat([f.amax(dim=1), f.mean(dim=1)], dim=-1)

        L = len(self.config.levels)
        for depth, (upc, mlp, convs) in enumerate(zip(self.up_convs, self.up_mlps, self.up_level_convs)):
            coarse, fine = L - depth, L - depth - 1
            parts = [g.interpolate(f, fine, coarse), skips[fine]]
            if isinstance(upc, InvariantConv):
                parts.append(g.conv(upc, fine, coarse, f))
            f = mlp(torch.cat(parts, dim=-1))
            for m in convs:
                f = g.conv(m, fine, fine, f)
        return f, global_feat
