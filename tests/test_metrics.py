"""mIoU, threshold curve and DAS against hand-computed cases; the SE(3) protocol."""

from __future__ import annotations

import numpy as np
import pytest

from useek.data.records import KeypointShape
from useek.evaluation import dual_alignment_score, evaluate_method, iou_counts, pooled_miou, threshold_curve
from useek.geometry import apply_transform


def test_iou_counts_hand_case():
    gt = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)
    pred = np.array([[0.05, 0, 0], [1.0, 0.02, 0], [5, 5, 5], [6, 6, 6]], dtype=float)
    # two GT found, one GT missed; two predictions far from everything
    assert iou_counts(pred, gt, 0.1) == (3, 1, 2)
    # pooled over two shapes: (3-1 + 3-0) / (3+2 + 3+0) = 5/8
    assert pooled_miou([pred, gt], [gt, gt], [0.1, 0.1]) == pytest.approx(5 / 8)


def test_miou_edge_cases():
    gt = np.zeros((2, 3))
    assert iou_counts(np.zeros((0, 3)), gt, 0.1) == (2, 2, 0)
    assert pooled_miou([gt], [gt], [0.0]) == 1.0
    with pytest.raises(ValueError, match="one entry per shape"):
        pooled_miou([gt], [gt, gt], [0.1])
    with pytest.raises(ValueError, match="NaN"):
        iou_counts(np.full((1, 3), np.nan), gt, 0.1)


def test_threshold_curve_is_monotone_and_hand_checked():
    gt = np.array([[0, 0, 0], [1, 0, 0]], dtype=float)
    pred = np.array([[0.15, 0, 0], [1.35, 0, 0]], dtype=float)
    curve = threshold_curve([pred], [gt], [1.0], [0.1, 0.2, 0.4])
    # at 0.1 nothing matches: 0/(2+2); at 0.2 one matches: 1/(2+1); at 0.4 both: 2/2
    assert curve.tolist() == pytest.approx([0.0, 1 / 3, 1.0])


def test_das_hand_case():
    gt = np.array([[0, 0, 0], [1, 0, 0]], dtype=float)
    consistent = np.stack([gt + 0.01, gt - 0.01, gt])
    assert dual_alignment_score(consistent, np.stack([gt] * 3)) == pytest.approx(1.0)
    # shape 2 has its channels swapped: forward index vectors [0,1],[0,1],[1,0]
    swapped = np.stack([gt, gt, gt[::-1]])
    # forward agreement: pairs (0,1) agree 2/2, (0,2) 0/2, (1,2) 0/2 -> 1/3; reverse likewise
    assert dual_alignment_score(swapped, np.stack([gt] * 3)) == pytest.approx(1 / 3)


class _Oracle:
    """Returns the ground truth of the shape whose transformed cloud it is given."""

    name = "oracle-test"

    def __init__(self, shapes):
        self.lookup = {s.points.shape[0]: s for s in shapes}

    def detect(self, points):
        shape = self.lookup[points.shape[0]]
        return points[shape.point_indices]


def _toy_shapes(n=4):
    rng = np.random.default_rng(0)
    shapes = []
    for i in range(n):
        pts = rng.normal(size=(100 + i, 3)).astype(np.float32)
        idx = np.array([0, 5, 9])
        shapes.append(KeypointShape("0", f"m{i}", pts, np.array([0, 1, 2]), idx, pts[idx]))
    return shapes


def test_protocol_moves_gt_with_cloud_and_scores_an_oracle():
    shapes = _toy_shapes()
    result = evaluate_method(_Oracle(shapes), shapes, "toy", seed=3)
    assert result.miou == pytest.approx(1.0)
    assert result.das == pytest.approx(1.0)
    for s, T, gt in zip(shapes, result.transforms, result.gt):
        assert np.allclose(apply_transform(T, s.keypoints_xyz), gt, atol=1e-5)
        assert not np.allclose(T, np.eye(4))
    again = evaluate_method(_Oracle(shapes), shapes, "toy", seed=3)
    assert np.array_equal(again.transforms, result.transforms)
    metrics = result.metrics()
    assert metrics["n_shapes"] == 4 and len(metrics["threshold_curve"]["miou"]) == 20


def test_protocol_rejects_nan_predictions():
    shapes = _toy_shapes(2)

    class Broken:
        name = "broken"

        def detect(self, points):
            return np.full((3, 3), np.nan)

    with pytest.raises(ValueError, match="invalid keypoints"):
        evaluate_method(Broken(), shapes, "toy")
