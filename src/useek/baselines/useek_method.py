"""The student as a registered keypoint method (``useek``)."""

from __future__ import annotations

import numpy as np

from useek.detector import DEFAULT_NMS_RADIUS, Detector
from useek.evaluation.registry import register_method


class DetectorMethod:
    """Adapter from :class:`~useek.detector.Detector` to the evaluator's method protocol."""

    def __init__(self, detector: Detector, name: str = "useek") -> None:
        self.detector = detector
        self.name = name

    def detect(self, points: np.ndarray) -> np.ndarray:
        return self.detector.detect(points).xyz


@register_method("useek")
def build_useek(category: str, model: str | None = None, nms_radius: float = DEFAULT_NMS_RADIUS, **_: object) -> DetectorMethod:
    """The student ``model`` (run folder or shipped name; default: the shipped model of the category)."""
    return DetectorMethod(Detector.load(model or category, category=category, nms_radius=nms_radius))
