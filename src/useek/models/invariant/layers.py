"""Layers of the student network: the low-rank continuous convolution on invariant pair scalars
(:class:`InvariantConv`), the unit MLP and the decoder's inverse-distance interpolation."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from useek.geometry.neighbors import gather
from useek.models.invariant.config import INTERP_NEIGHBORS, InvariantConvConfig
from useek.models.invariant.geometry import _safe_norm, _sq, _sub, neighbor_weights

__all__ = ["InvariantConv", "interpolate"]


class _UnitMLP(nn.Module):
    """Linear + LayerNorm + ReLU per width, on channel-last tensors."""

    def __init__(self, in_channels: int, widths: Sequence[int]):
        super().__init__()
        layers: list[nn.Module] = []
        c = in_channels
        for w in widths:
            layers += [nn.Linear(c, w), nn.LayerNorm(w), nn.ReLU(inplace=True)]
            c = w
        self.net = nn.Sequential(*layers)
        self.out_channels = c

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class InvariantConv(nn.Module):
    """Low-rank continuous convolution on invariant pair scalars (see the module docstring)."""

    def __init__(self, in_channels: int, spec: InvariantConvConfig, num_geometric: int, chiral: bool = True):
        super().__init__()
        self.spec = spec
        self.chiral = bool(chiral)
        self.anchor = nn.Linear(in_channels, spec.anchors) if spec.anchors else None
        self.proj = nn.Linear(in_channels, spec.in_proj) if spec.in_proj else None
        c = spec.in_proj or in_channels
        layers: list[nn.Module] = []
        g = num_geometric + spec.anchors * (3 if self.chiral else 2)
        for w in spec.hidden:
            layers += [nn.Linear(g, w), nn.ReLU(inplace=True)]
            g = w
        layers.append(nn.Linear(g, spec.rank))
        self.kernel = nn.Sequential(*layers)
        self.out = nn.Linear(spec.rank * c, spec.out)
        self.norm = nn.LayerNorm(spec.out)
        self.glob = nn.Linear(spec.out, spec.glob) if spec.glob else None
        self.out_channels = spec.out_channels

    def anchor_invariants(self, feats: Tensor, s: Tensor, r: Tensor, src: Tensor, eps: float) -> Tensor:
        """(B, Q, k, 2 or 3 per anchor) scalars of the learned anchors (geometry dtype)."""
        assert self.anchor is not None
        w = torch.softmax(self.anchor(feats), dim=1).to(src.dtype)  # (B, Ns, A)
        a = w.transpose(1, 2) @ src  # (B, A, 3), moves with the cloud
        e2 = eps * eps  # softened norms, as in pair_invariants
        n_a = (_sq(a.unbind(-1)) + e2).sqrt()  # (B, A)
        n_s = (_sq(s.unbind(-1)) + e2).sqrt()  # (B, Q)
        n_r = (_sq(r.unbind(-1)) + e2).sqrt()  # (B, Q, k)
        k = r.shape[2]
        cos_sa = (s @ a.transpose(1, 2)) / (n_s.unsqueeze(-1) * n_a.unsqueeze(1))  # (B, Q, A)
        ra = torch.einsum("bqkd,bad->bqka", r, a)
        parts = [cos_sa.unsqueeze(2).expand(-1, -1, k, -1), ra / (n_r.unsqueeze(-1) * n_a[:, None, None])]
        if self.chiral:  # det[s, r, a] = r . (a x s)
            axs = torch.linalg.cross(a.unsqueeze(1), s.unsqueeze(2).expand(-1, -1, a.shape[1], -1), dim=-1)
            det = torch.einsum("bqkd,bqad->bqka", r, axs)
            parts.append(det / ((n_s.unsqueeze(-1) * n_r).unsqueeze(-1) * n_a[:, None, None]))
        return torch.cat(parts, dim=-1)

    def forward(
        self,
        geo: Tensor,
        feats: Tensor,
        index: Tensor | None,
        weights: Tensor | None = None,
        anchor_geometry: tuple[Tensor, Tensor, Tensor, float] | None = None,
    ) -> Tensor:
        """``geo`` (B, Q, k, G) pair scalars, ``feats`` (B, Ns, C) source features, ``index``
        (B, Q, k) neighbour indices into the sources (None: all Ns sources, k = Ns),
        ``weights`` (B, Q, k) normalised neighbour weights (None: 1/k each).
        ``anchor_geometry`` = (query xyz (B, Q, 3), neighbour xyz (B, Q, k, 3), source xyz
        (B, Ns, 3), eps), needed when the convolution has anchors."""
        if self.anchor is not None:
            if anchor_geometry is None:
                raise ValueError("this convolution has anchors: pass anchor_geometry")
            s_xyz, r_xyz, src_xyz, eps = anchor_geometry
            extra = self.anchor_invariants(feats, s_xyz, r_xyz, src_xyz, eps)
            geo = torch.cat([geo, extra.to(geo.dtype)], dim=-1)
        f = self.proj(feats) if self.proj is not None else feats
        h = self.kernel(geo)  # (B, Q, k, rank)
        k = h.shape[2]
        if weights is not None:
            h = h * weights.unsqueeze(-1)
        if index is None:
            a = torch.einsum("bqnr,bnc->bqrc", h, f)
        else:
            B, Q = index.shape[:2]
            fn = gather(f, index)  # (B, Q, k, c)
            a = torch.matmul(h.reshape(B * Q, k, -1).transpose(1, 2), fn.reshape(B * Q, k, -1)).view(B, Q, -1)
        a = a.reshape(*a.shape[:2], -1)
        y = F.relu(self.norm(self.out(a if weights is not None else a * (1.0 / k))))
        if self.glob is not None:
            g = self.glob(y).amax(dim=1, keepdim=True).expand(-1, y.shape[1], -1)
            y = torch.cat([y, g], dim=-1)
        return y


def interpolate(
    coarse_feats: Tensor, fine_xyz: Tensor, coarse_xyz: Tensor, index: Tensor, eps: float, taper: float
) -> Tensor:
    """Inverse-distance interpolation from the nearest coarse points.

    ``index`` (B, Nf, j) holds the sorted nearest coarse points. With ``j`` = 4 the first three
    are interpolated with weights ``taper_weight / d`` (see :func:`neighbor_weights`, the fourth
    is the boundary), so that the result is continuous when the third and fourth swap; with
    fewer (tiny clouds) all are used with weights ``1 / d``.
    """
    diff = _sub(fine_xyz.unsqueeze(2).unbind(-1), gather(coarse_xyz, index).unbind(-1))
    d = _safe_norm(_sq(diff), eps)
    if index.shape[-1] > INTERP_NEIGHBORS:
        w = neighbor_weights(d[..., : INTERP_NEIGHBORS + 1], taper, eps) / d[..., :INTERP_NEIGHBORS]
        index = index[..., :INTERP_NEIGHBORS]
    else:
        w = 1.0 / d
    w = (w / w.sum(-1, keepdim=True)).to(coarse_feats.dtype)
    return (gather(coarse_feats, index) * w.unsqueeze(-1)).sum(2)
