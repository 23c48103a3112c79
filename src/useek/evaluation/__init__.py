"""Keypoint evaluation: metrics, the SE(3) protocol and the method registry."""

from useek.evaluation.metrics import dual_alignment_score, iou_counts, pooled_miou, threshold_curve
from useek.evaluation.protocol import EvaluationResult, evaluate_method, shape_transform
from useek.evaluation.registry import KeypointMethod, available_methods, build_method, register_method

__all__ = [
    "EvaluationResult",
    "KeypointMethod",
    "available_methods",
    "build_method",
    "dual_alignment_score",
    "evaluate_method",
    "iou_counts",
    "pooled_miou",
    "register_method",
    "shape_transform",
    "threshold_curve",
]
