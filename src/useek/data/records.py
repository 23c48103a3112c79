"""In-memory record of one annotated shape, shared by the real-data loader and the generator."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class KeypointShape:
    """One point cloud with its ground-truth semantic keypoints.

    The cloud lives in KeypointNet's frame (ShapeNetCore.v2 ``model_normalized``: centred,
    bounding-box diagonal 1, y up). Each keypoint is a point of the cloud:
    ``points[point_indices[i]] == keypoints_xyz[i]``.

    Attributes:
        class_id: ShapeNet synset id of the category.
        model_id: shape identifier, unique within the category.
        points: float32 array (N, 3).
        semantic_ids: int array (G,) of KeypointNet semantic ids.
        point_indices: int array (G,) of indices into ``points``.
        keypoints_xyz: float32 array (G, 3) of keypoint positions.
    """

    class_id: str
    model_id: str
    points: np.ndarray
    semantic_ids: np.ndarray
    point_indices: np.ndarray
    keypoints_xyz: np.ndarray

    @property
    def key(self) -> str:
        """The ``<class_id>-<model_id>`` key used by the official split files."""
        return f"{self.class_id}-{self.model_id}"

    def select(self, semantic_ids: tuple[int, ...] | list[int]) -> "KeypointShape | None":
        """Keep only ``semantic_ids``, in that order.

        Returns ``None`` when any requested id is missing or annotated more than once, the
        paper's rule for which shapes enter evaluation.
        """
        order = []
        for sid in semantic_ids:
            hits = np.flatnonzero(self.semantic_ids == sid)
            if hits.size != 1:
                return None
            order.append(int(hits[0]))
        idx = np.asarray(order, dtype=np.int64)
        return KeypointShape(
            class_id=self.class_id,
            model_id=self.model_id,
            points=self.points,
            semantic_ids=self.semantic_ids[idx],
            point_indices=self.point_indices[idx],
            keypoints_xyz=self.keypoints_xyz[idx],
        )

    def canonical_span(self) -> float:
        """Longest coordinate span (max - min over x, y, z) of the canonical cloud.

        The evaluation threshold is ``0.1 x`` this span (0.2 in units where it is 2).
        """
        span = self.points.max(axis=0) - self.points.min(axis=0)
        return float(span.max())
