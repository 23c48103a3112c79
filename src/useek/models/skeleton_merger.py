"""Skeleton Merger teacher (Shi et al. 2021): keypoints as convex combinations of input points.

Pipeline of :class:`SkeletonMerger` for a batch of normalised clouds P (B, N, 3):

1. a PointNet++ MSG encoder gives per-point features and a global feature (or the SE(3)-invariant
   network of :mod:`useek.models.invariant`, for the "w/ SPRIN encoder" baseline);
2. a per-point head gives K channel scores; log-softmax over the K channels of each point, a
   K x K linear mix, then a softmax over the N points gives W (B, K, N) with rows on the simplex;
3. keypoints = W @ P (B, K, 3): convex combinations of input points, inside their convex hull;
4. one skeleton per keypoint pair (i < j, in ``torch.triu_indices`` order): S points evenly
   spaced on the segment from keypoint i to keypoint j plus a learnable offset table
   (pairs, S, 3) shared by all clouds;
5. one activation strength per pair in (0, 1) from the global feature (MLP, sigmoid).

The self-supervised loss that trains it is :func:`useek.training.skeleton_loss.composite_chamfer_loss`.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from useek.models.config import SkeletonMergerConfig
from useek.models.invariant import InvariantIndices, InvariantNet, InvariantNetConfig
from useek.models.pointnet2 import PointNet2, PointNet2Indices, SharedMLP

__all__ = ["SkeletonMerger", "SkeletonMergerConfig", "SkeletonMergerOutput"]


class SkeletonMergerOutput(NamedTuple):
    """Outputs of :meth:`SkeletonMerger.forward` (B clouds, N points, K keypoints, P pairs, S samples).

    Attributes:
        keypoints: (B, K, 3), ``weights @ points``.
        weights: (B, K, N), non-negative, each row sums to 1 over the points.
        skeletons: (B, P, S, 3) skeleton points, offsets included.
        activations: (B, P) pair activation strengths in (0, 1).
        offsets: (P, S, 3) the learnable offset table (a parameter view, shared over the batch).
        scores: (B, N, K) raw per-point channel scores of the head (before the log-softmax).
    """

    keypoints: Tensor
    weights: Tensor
    skeletons: Tensor
    activations: Tensor
    offsets: Tensor
    scores: Tensor


class InvariantEncoder(nn.Module):
    """The invariant network as an encoder: ``forward(points, indices) -> (per-point features,
    global feature)``, the interface of :class:`PointNet2` (the network's own logit head is not
    built)."""

    def __init__(self, config: InvariantNetConfig):
        super().__init__()
        self.net = InvariantNet(config)
        del self.net.head_mlp  # unused: the teacher has its own head
        self.point_channels = config.point_channels
        self.global_channels = config.global_channels

    def compute_indices(self, points: Tensor) -> InvariantIndices:
        return self.net.compute_indices(points)

    def forward(self, points: Tensor, indices: InvariantIndices | None = None) -> tuple[Tensor, Tensor]:
        return self.net.encode(points, indices)


class SkeletonMerger(nn.Module):
    """The teacher network; see the module docstring. ``forward(points, indices=None)``."""

    def __init__(self, config: SkeletonMergerConfig | None = None):
        super().__init__()
        self.config = config if config is not None else SkeletonMergerConfig()
        cfg = self.config
        K, P, S = cfg.num_keypoints, cfg.num_pairs, cfg.skeleton_samples
        self.encoder = PointNet2(cfg.encoder) if cfg.encoder_kind == "pointnet2" else InvariantEncoder(cfg.encoder)
        self.head = SharedMLP(self.encoder.point_channels, cfg.head_hidden) if cfg.head_hidden else nn.Identity()
        head_out = cfg.head_hidden[-1] if cfg.head_hidden else self.encoder.point_channels
        self.head_dropout = nn.Dropout(cfg.head_dropout) if cfg.head_dropout > 0 else nn.Identity()
        self.head_out = nn.Linear(head_out, K)
        self.mix = nn.Linear(K, K)
        g = self.encoder.global_channels
        self.activation_mlp = SharedMLP(g, cfg.activation_mlp) if cfg.activation_mlp else nn.Identity()
        act_in = cfg.activation_mlp[-1] if cfg.activation_mlp else g
        self.activation_out = nn.Linear(act_in, P)
        self.offsets = nn.Parameter(torch.randn(P, S, 3) * cfg.offset_init_std)
        self.register_buffer("pair_index", torch.triu_indices(K, K, offset=1), persistent=False)
        self.register_buffer("interp", torch.linspace(0.0, 1.0, S), persistent=False)

    @property
    def num_keypoints(self) -> int:
        return self.config.num_keypoints

    @property
    def num_pairs(self) -> int:
        return self.config.num_pairs

    def compute_indices(self, points: Tensor) -> PointNet2Indices | InvariantIndices:
        """Encoder neighbour structure of ``points`` (pose-independent; cache it per cloud)."""
        return self.encoder.compute_indices(points)

    def keypoint_weights(self, points: Tensor, indices: PointNet2Indices | InvariantIndices | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """``(weights (B, K, N), scores (B, N, K), global_features (B, G))`` without the skeletons."""
        feats, glob = self.encoder(points, indices)
        scores = self.head_out(self.head_dropout(self.head(feats)))  # (B, N, K)
        mixed = self.mix(F.log_softmax(scores, dim=-1))
        weights = F.softmax(mixed, dim=1).transpose(1, 2)  # softmax over the N points
        return weights, scores, glob

    def forward(self, points: Tensor, indices: PointNet2Indices | InvariantIndices | None = None) -> SkeletonMergerOutput:
        """Run the teacher on normalised clouds ``points`` (B, N, 3)."""
        weights, scores, glob = self.keypoint_weights(points, indices)
        keypoints = torch.bmm(weights, points)  # (B, K, 3)
        start = keypoints[:, self.pair_index[0]]  # (B, P, 3)
        end = keypoints[:, self.pair_index[1]]
        t = self.interp.view(1, 1, -1, 1).to(points.dtype)
        skeletons = start.unsqueeze(2) * (1.0 - t) + end.unsqueeze(2) * t + self.offsets
        activations = torch.sigmoid(self.activation_out(self.activation_mlp(glob)))
        return SkeletonMergerOutput(keypoints, weights, skeletons, activations, self.offsets, scores)
