"""Composite Chamfer loss of Skeleton Merger (pure functions, vectorised).

For a cloud X (N points), skeletons S_p (P pairs of S points each) with activations a_p in (0, 1)
and the learnable offset table O (P, S, 3), with the "sqrt distance" d(x, y) = sqrt(eps + |x-y|^2)
of the reference code:

* fidelity  = (1/P) sum_p a_p * mean_{s in S_p} min_{x in X} d(s, x)
  every skeleton point should lie on the cloud, in proportion to its pair's activation;
* coverage  = mean_{x in X} sum_j w_j(x) * D_(j)(x)
  with D_p(x) = min_{s in S_p} d(x, s), the pairs sorted by D_p(x) ascending (order (j)) and
  w_(j) = min(a_(j), max(0, 1 - sum_{i<j} a_(i))): each point is covered by unit activation
  mass taken from its nearest skeletons first;
* uncovered = coverage_penalty * mean_x max(0, 1 - sum_j a_j), the part of the unit mass no
  skeleton could supply (x20 in the reference);
* offsets   = offset_weight * sum |O|^2 (0.01 x the squared L2 norm of the whole table).

Each term is averaged over the batch; total = fidelity + coverage + uncovered + offsets.

Nearest neighbours are found under ``no_grad`` on squared distances; the distances of the chosen
pairs are then recomputed exactly, so gradients flow only through the selected pairs (the same
gradient as differentiating the min) without back-propagating through the full distance matrix.
"""

from __future__ import annotations

import torch
from torch import Tensor

from useek.models.config import SkeletonLossConfig
from useek.geometry.neighbors import gather as gather_points
from useek.geometry.neighbors import square_distances

__all__ = ["SkeletonLossConfig", "composite_chamfer_loss", "skeleton_merger_loss"]

_CHUNK_ELEMENTS = 1 << 25  # distance entries per no-grad chunk (128 MiB of float32)


def _nearest_indices(points: Tensor, skel_flat: Tensor, P: int, S: int) -> tuple[Tensor, Tensor]:
    """For each skeleton point its nearest cloud point (B, P*S); for each pair and cloud point
    the nearest sample of that pair (B, P, N). No autograd; chunked over the batch to bound memory.

    The distance matrix is laid out skeleton-major (b, P*S, N) so both reductions run over
    contiguous or vectorisable dimensions (about 2x faster on CPU than the cloud-major layout).
    """
    B, N, _ = points.shape
    step = max(1, _CHUNK_ELEMENTS // max(N * P * S, 1))
    to_cloud, to_skel = [], []
    with torch.no_grad():
        for b0 in range(0, B, step):
            x = points[b0 : b0 + step].detach()
            y = skel_flat[b0 : b0 + step].detach()
            d2 = square_distances(y, x)  # (b, P*S, N)
            to_cloud.append(d2.min(dim=-1).indices)
            to_skel.append(d2.view(-1, P, S, N).min(dim=2).indices)
    return torch.cat(to_cloud), torch.cat(to_skel)


def composite_chamfer_loss(
    points: Tensor,
    skeletons: Tensor,
    activations: Tensor,
    offsets: Tensor | None = None,
    *,
    coverage_penalty: float = 20.0,
    offset_weight: float = 0.01,
    eps: float = 1e-4,
) -> tuple[Tensor, dict[str, Tensor]]:
    """Composite Chamfer loss (see the module docstring).

    Args:
        points: (B, N, 3) the input clouds (normalised frame).
        skeletons: (B, P, S, 3) skeleton points.
        activations: (B, P) pair activations in [0, 1].
        offsets: the learnable offset table (any shape, e.g. (P, S, 3)); None skips that term.
        coverage_penalty: weight of the uncovered activation mass.
        offset_weight: weight of the sum of squared offsets.
        eps: added to squared distances under the square root (smooth at 0).

    Returns:
        ``(total, parts)``: a scalar tensor and a dict of scalar tensors ``fidelity``,
        ``coverage``, ``uncovered`` and ``offsets`` (each already weighted; they add up to
        ``total``), plus ``total``.
    """
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points: expected (B, N, 3), got {tuple(points.shape)}")
    if skeletons.ndim != 4 or skeletons.shape[-1] != 3 or skeletons.shape[0] != points.shape[0]:
        raise ValueError(f"skeletons: expected (B, P, S, 3) with B={points.shape[0]}, got {tuple(skeletons.shape)}")
    B, N, _ = points.shape
    _, P, S, _ = skeletons.shape
    if activations.shape != (B, P):
        raise ValueError(f"activations: expected {(B, P)}, got {tuple(activations.shape)}")

    skel_flat = skeletons.reshape(B, P * S, 3)
    to_cloud, to_skel = _nearest_indices(points, skel_flat, P, S)
    # (a) fidelity: skeleton points -> nearest cloud point, weighted by the pair's activation
    nearest_cloud = gather_points(points, to_cloud)  # (B, P*S, 3)
    d_fid = torch.sqrt(eps + (skel_flat - nearest_cloud).pow(2).sum(-1)).view(B, P, S).mean(-1)  # (B, P)
    fidelity = (d_fid * activations).sum(-1).mean() / P

    # (b) coverage: cloud points -> nearest sample of each pair, unit mass from the nearest pairs
    flat_index = to_skel + (torch.arange(P, device=points.device) * S).view(1, P, 1)  # (B, P, N)
    nearest_skel = gather_points(skel_flat, flat_index)  # (B, P, N, 3)
    d_cov = torch.sqrt(eps + (points.unsqueeze(1) - nearest_skel).pow(2).sum(-1)).transpose(1, 2)  # (B, N, P)
    d_sorted, order = d_cov.sort(dim=-1)
    a_sorted = activations.unsqueeze(1).expand(B, N, P).gather(-1, order)
    mass_before = a_sorted.cumsum(dim=-1) - a_sorted
    w = torch.minimum(a_sorted, (1.0 - mass_before).clamp_min(0.0))
    coverage = (w * d_sorted).sum(-1).mean()
    uncovered = coverage_penalty * (1.0 - activations.sum(-1)).clamp_min(0.0).mean()

    # (c) offsets regulariser
    if offsets is None:
        reg = points.new_zeros(())
    else:
        reg = offset_weight * offsets.pow(2).sum()

    total = fidelity + coverage + uncovered + reg
    parts = {"fidelity": fidelity, "coverage": coverage, "uncovered": uncovered, "offsets": reg, "total": total}
    return total, parts


def skeleton_merger_loss(points: Tensor, output, config: SkeletonLossConfig | None = None) -> tuple[Tensor, dict[str, Tensor]]:
    """:func:`composite_chamfer_loss` on a :class:`~useek.models.skeleton_merger.SkeletonMergerOutput`."""
    cfg = config if config is not None else SkeletonLossConfig()
    return composite_chamfer_loss(
        points,
        output.skeletons,
        output.activations,
        output.offsets,
        coverage_penalty=cfg.coverage_penalty,
        offset_weight=cfg.offset_weight,
        eps=cfg.eps,
    )
