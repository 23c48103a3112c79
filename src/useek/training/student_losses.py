"""Student losses (pure torch functions).

* :func:`sampled_bce`: BCE on per-point K-channel logits against the pseudo-label masks, over
  every positive of a channel plus ``factor`` times as many randomly sampled negatives of that
  channel (importance sampling: positives are 1-4 % of the points, so plain BCE would be swamped
  by easy negatives). Vectorised: negatives are the lowest-ranked points under uniform noise.
* :func:`kl_to_teacher`: the "USEEK w/ KL" variant: per channel, a softmax over the points is
  fitted to the teacher's weight distribution by KL divergence.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def negative_sample_mask(masks: Tensor, noise: Tensor, factor: float) -> Tensor:
    """Boolean (B, N, K): for each (cloud, channel), ``ceil(factor x #positives)`` negatives
    (at least one) chosen as the negatives with the smallest ``noise``."""
    pos = masks > 0.5
    wanted = torch.ceil(factor * pos.sum(dim=1, keepdim=True).float()).clamp_min(1.0)
    key = torch.where(pos, torch.full_like(noise, float("inf")), noise)
    rank = key.argsort(dim=1).argsort(dim=1)
    return (~pos) & (rank < wanted)


def sampled_bce(logits: Tensor, masks: Tensor, noise: Tensor, factor: float = 3.0) -> Tensor:
    """BCE over all positives and the sampled negatives (see the module docstring), averaged
    within each cloud, then over the clouds (so equal shards of a batch average to the batch).

    Args:
        logits: (B, N, K) raw scores.
        masks: (B, N, K) pseudo-labels (bool or 0/1).
        noise: (B, N, K) uniform noise that picks the negatives (from the trainer's generator).
        factor: negatives per positive; ``inf`` uses every negative (plain BCE).
    """
    if logits.shape != masks.shape or noise.shape != masks.shape:
        raise ValueError(f"logits {tuple(logits.shape)}, masks {tuple(masks.shape)} and noise must match")
    target = (masks > 0.5).to(logits.dtype)
    if factor == float("inf"):
        selected = torch.ones_like(target, dtype=torch.bool)
    else:
        selected = (target > 0.5) | negative_sample_mask(masks, noise, factor)
    bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    per_cloud = (bce * selected).sum(dim=(1, 2)) / selected.sum(dim=(1, 2)).clamp_min(1)
    return per_cloud.mean()


def kl_to_teacher(logits: Tensor, teacher_weights: Tensor) -> Tensor:
    """Mean over clouds and channels of KL(teacher || softmax over points of the logits).

    Args:
        logits: (B, N, K).
        teacher_weights: (B, K, N), each row a distribution over the N points.
    """
    log_q = F.log_softmax(logits.transpose(1, 2), dim=-1)
    t = teacher_weights / teacher_weights.sum(dim=-1, keepdim=True).clamp_min(1e-12)
    kl = torch.xlogy(t, t) - t * log_q
    return kl.sum(dim=-1).mean()
