"""Networks: the PointNet++ MSG encoder and the Skeleton Merger teacher, with their configs."""

from useek.models.config import PointNet2Config, SetAbstractionConfig, SkeletonLossConfig, SkeletonMergerConfig
from useek.models.pointnet2 import PointNet2, PointNet2Indices, PointNet2Output, compute_indices
from useek.models.profiling import count_parameters, estimate_flops
from useek.models.skeleton_merger import SkeletonMerger, SkeletonMergerOutput

__all__ = [
    "PointNet2",
    "PointNet2Config",
    "PointNet2Indices",
    "PointNet2Output",
    "SetAbstractionConfig",
    "SkeletonLossConfig",
    "SkeletonMerger",
    "SkeletonMergerConfig",
    "SkeletonMergerOutput",
    "compute_indices",
    "count_parameters",
    "estimate_flops",
]
