"""Geometry of the student network, without learnable parameters: the unit-sphere
normalisation, the rotation-invariant pair scalars and the tapered neighbour weights (see the
package docstring for why they are invariant)."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["NEIGHBOR_WEIGHT_FLOOR", "neighbor_weights", "normalize_clouds", "pair_invariants"]


def normalize_clouds(points: Tensor, dtype: torch.dtype = torch.float64, eps: float = 1e-12) -> Tensor:
    """Centre (B, N, 3) clouds on their centroids and divide by their largest point norm.

    A cloud of identical points becomes all zeros. Differentiable, with finite gradients.
    """
    P = points.to(dtype)
    X = P - P.mean(dim=1, keepdim=True)
    sq = (X * X).sum(-1)
    scale = sq.max(dim=1, keepdim=True).values.clamp_min(eps * eps).sqrt()
    return X / scale.unsqueeze(-1)


def _safe_norm(sq: Tensor, eps: float) -> Tensor:
    return sq.clamp_min(eps * eps).sqrt()


def _sq(v: tuple[Tensor, Tensor, Tensor]) -> Tensor:
    # Component-wise: a reduction over a trailing dimension of size 3 is several times slower.
    return v[0] * v[0] + v[1] * v[1] + v[2] * v[2]


def _sub(a: tuple[Tensor, ...], b: tuple[Tensor, ...]) -> tuple[Tensor, Tensor, Tensor]:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def pair_invariants(
    s: Tensor,
    r: Tensor,
    scale: float,
    eps: float,
    chiral: bool,
    out_dtype: torch.dtype | None = None,
    weights: Tensor | None = None,
    local_eps: float = 0.05,
) -> Tensor:
    """Rotation-invariant scalars of every (query ``s``, neighbour ``r``) pair.

    Args:
        s: (B, Q, 3) query points (origin = the cloud's centroid).
        r: (B, Q, k, 3) their neighbours; ``m`` is their mean over ``k`` (weighted by
            ``weights`` (B, Q, k) when given).
        scale: neighbourhood length scale; the local lengths are divided by it.
        eps: softening length of the vectors ``s, r, m`` from the origin.
        chiral: append the signed volume (a pseudo-scalar).
        out_dtype: dtype of the result (default: that of the inputs).
        weights: neighbour weights for the mean ``m`` (default: uniform).
        local_eps: softening length of the local vectors ``r-s, m-s, m-r``, times ``scale``.

    Returns:
        (B, Q, k, 12 or 13), contiguous: ``cos(s, r)`` (angle about the origin), ``|s|``, ``|r|``,
        ``|m|``, ``|r-s|/l``, ``|m-r|/l``, ``|s-m|/l``, the cosines at ``s``, ``r`` and ``m`` of
        the triangle (s, r, m), ``cos(r-s, s)``, ``cos(m-s, s)``, and optionally
        ``det[s, r-s, m-s] / (|s| |r-s| |m-s|)``. Finite, with finite gradients, for
        any input (zero vectors give cosines of 0).

    Every dot product comes from the six squared edge lengths of the tetrahedron (o, s, r, m)
    (law of cosines): exact in float64 at these scales, and ``r == s`` gives exactly 0. Norms
    are softened, ``|v| -> sqrt(|v|^2 + e^2)``, everywhere (lengths, and the denominators of
    cosines and of the signed volume): the direction of a vector much shorter than ``e`` is
    rounding noise, and softening bounds its effect on the cosines by ``noise / e`` while
    leaving vectors longer than a few ``e`` alone (a 0.1% change at ``20 e``). ``e`` is ``eps``
    for vectors from the origin and ``local_eps * scale`` for local ones: ``m`` can come
    arbitrarily close to ``s``.
    """
    if weights is None:
        m = r.mean(dim=2)  # (B, Q, 3)
    else:
        wn = weights / weights.sum(-1, keepdim=True)
        m = (r * wn.unsqueeze(-1)).sum(2)
    sv = tuple(c.unsqueeze(-1) for c in s.unbind(-1))  # (B, Q, 1) each
    mv = tuple(c.unsqueeze(-1) for c in m.unbind(-1))
    rv = r.unbind(-1)  # (B, Q, k) each
    rs, mr, ms = _sub(rv, sv), _sub(mv, rv), _sub(mv, sv)
    ss, rr, mm = _sq(sv), _sq(rv), _sq(mv)
    d_rs, d_mr, d_ms = _sq(rs), _sq(mr), _sq(ms)
    eg2, el2 = eps * eps, (local_eps * scale) ** 2
    n_s, n_r, n_m = (ss + eg2).sqrt(), (rr + eg2).sqrt(), (mm + eg2).sqrt()
    n_rs, n_mr, n_ms = (d_rs + el2).sqrt(), (d_mr + el2).sqrt(), (d_ms + el2).sqrt()
    shape = d_rs.shape
    inv = 1.0 / scale
    feats = [
        (ss + rr - d_rs) / (2.0 * n_s * n_r),  # cos of the angle s-o-r
        n_s.expand(shape),
        n_r,
        n_m.expand(shape),
        n_rs * inv,
        n_mr * inv,
        (n_ms * inv).expand(shape),
        (d_rs + d_ms - d_mr) / (2.0 * n_rs * n_ms),  # triangle (s, r, m): cos at s
        (d_rs + d_mr - d_ms) / (2.0 * n_rs * n_mr),  # cos at r
        (d_ms + d_mr - d_rs) / (2.0 * n_ms * n_mr),  # cos at m
        (rr - ss - d_rs) / (2.0 * n_rs * n_s),  # cos between r - s and s (outward offset?)
        ((mm - ss - d_ms) / (2.0 * n_ms * n_s)).expand(shape),  # cos between m - s and s
    ]
    if chiral:
        # det[s, r - s, m - s] = r . ((m - s) x s)   (the s . (...) term vanishes)
        cx = ms[1] * sv[2] - ms[2] * sv[1]
        cy = ms[2] * sv[0] - ms[0] * sv[2]
        cz = ms[0] * sv[1] - ms[1] * sv[0]
        det = rv[0] * cx + rv[1] * cy + rv[2] * cz
        feats.append(det / (n_s * n_rs * n_ms))
    out = torch.empty((*shape, len(feats)), dtype=out_dtype or s.dtype, device=s.device)
    for i, f in enumerate(feats):  # one strided copy (with the cast) per feature: cheaper than stack
        out[..., i].copy_(f)
    return out


NEIGHBOR_WEIGHT_FLOOR = 1e-6


def neighbor_weights(dist: Tensor, taper: float, eps: float) -> Tensor:
    """Weights (B, Q, k) of the k nearest neighbours from their distances ``dist`` (B, Q, k + 1),
    sorted, whose last entry ``D`` is the first point left out.

    ``w = clip((D - d) / (taper * D + eps), 0, 1) + 1e-6``: 1 well inside the neighbourhood,
    falling to ~0 at its edge. When two points swap places across the edge (a near-tie, e.g.
    after float32 rounding of a rotated cloud) both have weight ~0, so the weighted result moves
    continuously instead of jumping by one neighbour's share. The floor keeps an all-equidistant
    neighbourhood (coincident points) defined: uniform weights.
    """
    D = dist[..., -1:]
    ramp = ((D - dist[..., :-1]) / (taper * D + eps)).clamp(0.0, 1.0)
    return ramp + NEIGHBOR_WEIGHT_FLOOR

