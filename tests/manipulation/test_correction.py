"""The closed loop's pose algebra with exact poses: a correction from the observed relation in the
hand brings the object's frame onto the target; the open-loop place does not once it slipped."""

import numpy as np
import pytest

from useek.geometry.transforms import axis_angle_to_matrix, make_transform, pose_error, random_transform
from useek.manipulation.correction import InHandRelation, corrected_place, hand_T_frame, look_again


def _setup(seed: int = 0):
    rng = np.random.default_rng(seed)
    pick = random_transform(rng)  # the executed grasp
    frame0 = pick @ make_transform(random_transform(rng)[:3, :3], [0.02, 0.0, 0.03])  # the object's frame before the grasp, near the grasp
    target = random_transform(rng)
    # the object turns in the hand by a known rotation about the fingers' closing axis, through the grasp point
    slip = make_transform(axis_angle_to_matrix(np.array([0.0, 1.0, 0.0]), 0.4), [0.0, 0.01, 0.0])
    lifted = pick @ make_transform(None, [0.0, 0.0, 0.15])  # the hand after the lift (any motion: the relation is what counts)
    true_relation = slip @ hand_T_frame(frame0, pick)
    return frame0, pick, target, lifted, true_relation


@pytest.mark.parametrize("seed", range(5))
def test_the_corrected_place_brings_a_slipped_object_onto_the_target(seed):
    frame0, pick, target, lifted, true_relation = _setup(seed)
    frame_now = lifted @ true_relation  # what a perfect look sees
    place = corrected_place(target, frame_now, lifted)
    achieved = place @ true_relation  # the object's frame once the hand is at the place
    assert pose_error(achieved, target) == pytest.approx((0.0, 0.0), abs=1e-6)  # arccos near 0: 1e-7 rad
    open_loop = InHandRelation.at_grasp(frame0, pick).place(target, lifted)
    np.testing.assert_allclose(open_loop, target @ np.linalg.inv(frame0) @ pick, atol=1e-12)  # the open-loop formula
    assert pose_error(open_loop @ true_relation, target)[1] == pytest.approx(0.4, abs=1e-9)  # open loop keeps the slip


def test_a_look_corrects_only_beyond_its_tolerance():
    frame0, pick, target, lifted, true_relation = _setup(1)
    assumed = InHandRelation.at_grasp(frame0, pick)
    moved = look_again(assumed, lifted @ true_relation, lifted, "lifted", 0.005, 0.03)
    assert moved.corrected and moved.relation.source == "lifted" and moved.moved_rad == pytest.approx(0.4, abs=1e-9)
    np.testing.assert_allclose(moved.relation.hand_T_frame, true_relation, atol=1e-12)
    nudge = make_transform(axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), 0.01))
    still = look_again(moved.relation, lifted @ nudge @ true_relation, lifted, "pre-place", 0.005, 0.03)
    assert not still.corrected and still.relation is moved.relation  # within the tolerance: the place stays
    always = look_again(moved.relation, lifted @ nudge @ true_relation, lifted, "pre-place", 0.0, 0.0)
    assert always.corrected and always.relation.source == "pre-place"


def test_a_look_that_sees_an_impossible_slip_keeps_the_place():
    """A frame flipped by a perception error (a half turn about the object's axis) is not a slip the
    fingers allow: beyond the largest plausible slip, the look leaves the assumed relation."""
    frame0, pick, target, lifted, true_relation = _setup(2)
    grasped = InHandRelation.at_grasp(frame0, pick)
    flipped = lifted @ true_relation @ make_transform(np.diag([-1.0, 1.0, -1.0]))
    out = look_again(grasped, flipped, lifted, "lifted", 0.005, 0.03, grasped, 0.05, 1.0)
    assert out.implausible and not out.corrected and out.relation is grasped
    fine = look_again(grasped, lifted @ true_relation, lifted, "lifted", 0.005, 0.03, grasped, 0.05, 1.0)
    assert fine.corrected and not fine.implausible  # the real 0.4 rad slip is within reach
