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


def test_das_averages_both_directions_on_an_asymmetric_case():
    # three GT keypoints on a line, two predicted channels; no distance ties anywhere
    gt = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=float)
    a = np.array([[0, 0, 0], [1.9, 0, 0]], dtype=float)  # channel 1 near GT 2
    b = np.array([[0, 0, 0], [1.0, 0, 0]], dtype=float)  # channel 1 on GT 1
    # forward (nearest GT of each channel): a -> [0, 2], b -> [0, 1], a -> [0, 2]
    #   pairs (a,b) agree 1/2, (a,a') 2/2, (b,a') 1/2: (1 + 2 + 1) / (3 pairs x 2 channels) = 2/3
    # reverse (nearest channel of each GT): a -> [0, 1, 1] (GT 1 is 1.0 from ch 0, 0.9 from ch 1),
    #   b -> [0, 1, 1]: every pair agrees on all three, 1
    # DAS = (2/3 + 1) / 2 = 5/6; forward alone would give 2/3, reverse alone 1
    preds, gts = np.stack([a, b, a]), np.stack([gt] * 3)
    assert dual_alignment_score(preds, gts) == pytest.approx(5 / 6)


class _Offset:
    """Returns each shape's ground truth (moved with its cloud) displaced by ``factor`` x the
    shape's longest canonical span, each keypoint in its own random direction."""

    name = "offset-test"

    def __init__(self, shapes, factor):
        self.lookup = {s.points.shape[0]: s for s in shapes}
        self.factor = factor
        self.rng = np.random.default_rng(1)

    def detect(self, points):
        shape = self.lookup[points.shape[0]]
        kp = points[shape.point_indices].astype(np.float64)
        d = self.rng.normal(size=kp.shape)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return kp + self.factor * shape.canonical_span() * d


def _box_shapes(n=3):
    """Clouds in a 4 x 2 x 1 box (longest span 4, diagonal ~4.6) with keypoints at three far
    corners, so a displaced keypoint can only ever match its own ground truth."""
    rng = np.random.default_rng(2)
    shapes = []
    for i in range(n):
        pts = rng.uniform(0, 1, size=(200 + i, 3)) * [4.0, 2.0, 1.0]
        pts[:3] = [[0, 0, 0], [4, 0, 0], [4, 2, 1]]
        pts = pts.astype(np.float32)
        idx = np.array([0, 1, 2])
        shapes.append(KeypointShape("0", f"b{i}", pts, np.array([0, 1, 2]), idx, pts[idx]))
    return shapes


def test_threshold_is_a_tenth_of_the_longest_canonical_span():
    shapes = _box_shapes()
    assert all(s.canonical_span() == pytest.approx(4.0) for s in shapes)
    # off by 0.09 x span (0.36): every keypoint found, nothing spurious
    near = evaluate_method(_Offset(shapes, 0.09), shapes, "toy", seed=3)
    assert near.miou == pytest.approx(1.0)
    # off by 0.11 x span (0.44): every keypoint missed and every prediction a false positive,
    # 0 / (3 + 3) per shape (a threshold of 0.1 x the box diagonal, 0.46, would still hit)
    far = evaluate_method(_Offset(shapes, 0.11), shapes, "toy", seed=3)
    assert far.miou == 0.0
    assert np.allclose(far.thresholds, 0.4)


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
