"""Task frames and one-shot imitation (pure pose algebra): equivariance, the declared axes on
canonical procedural shapes, degenerate keypoints, and pick/place round trips."""

from __future__ import annotations

import numpy as np
import pytest

from useek.data.synthetic import generate_shape, sample_annotated_cloud
from useek.geometry import apply_transform, random_transform
from useek.geometry.transforms import make_transform, rotation_angle
from useek.manipulation.frames import FrameError, frame_rotation, frame_rule, load_frame_rules, parse_frame_rules, task_frame
from useek.manipulation.imitation import Demo, DetectorKeypoints, FixedKeypoints, OneShotImitation, approach_pose

CATEGORIES = ("airplane", "guitar", "knife", "mug")


def _shape(category: str, seed: int):
    record, _ = sample_annotated_cloud(generate_shape(category, seed), n_points=2048, seed=seed)
    kp = {int(s): record.keypoints_xyz[i].astype(np.float64) for i, s in enumerate(record.semantic_ids)}
    return record.points.astype(np.float64), kp


def _moved(T, points, kp):
    return apply_transform(T, points), {k: apply_transform(T, v[None])[0] for k, v in kp.items()}


@pytest.mark.parametrize("category", CATEGORIES)
def test_frames_are_proper_and_follow_the_canonical_axes(category):
    rule = frame_rule(category)
    seeds = 20 if category == "knife" else 5
    aligned = 0
    for seed in range(seeds):
        points, kp = _shape(category, seed)
        R = frame_rotation(rule, kp, points)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # every rule is declared to line up with the ShapeNet canonical axes of the category
        aligned += rotation_angle(R) < 0.35
    # the knife's roll comes from where the blade hangs, which a few blade styles (daggers, blunt
    # tips, spines high above the handle) do not show: it is right for most knives, not all
    assert aligned >= (0.75 * seeds if category == "knife" else seeds), (category, aligned, seeds)


@pytest.mark.parametrize("category", CATEGORIES)
def test_frames_are_exactly_equivariant(category):
    rule = frame_rule(category)
    points, kp = _shape(category, 11)
    frame = task_frame(rule, kp, points, origin_fraction=0.4)
    for seed in range(10):
        T = random_transform(seed)
        moved_points, moved_kp = _moved(T, points, kp)
        np.testing.assert_allclose(task_frame(rule, moved_kp, moved_points, origin_fraction=0.4), T @ frame, atol=1e-9)


def test_degenerate_keypoints_raise_or_fall_back():
    rule = frame_rule("airplane")
    points, kp = _shape("airplane", 3)
    same = dict(kp)
    same[2] = same[0].copy()  # tail on the nose
    with pytest.raises(FrameError, match="coincide"):
        frame_rotation(rule, same, points)
    collinear = dict(kp)
    axis = kp[2] - kp[0]
    collinear[3], collinear[5] = kp[0] + 0.2 * axis, kp[0] + 0.7 * axis  # wingtips on the body axis
    with pytest.raises(FrameError, match="parallel"):
        frame_rotation(rule, collinear, points)
    with pytest.raises(FrameError, match="missing"):
        frame_rotation(rule, {0: kp[0], 2: kp[2]}, points)
    # a declared fallback takes over: the fin top (id 9) above the body gives the y direction
    raw = {
        "airplane": {
            "primary": {"axis": "z", "from": [0], "to": [2]},
            "secondary": {"axis": "x", "from": [3], "to": [5]},
            "fallback": {"axis": "y", "from": [0], "to": [9]},
            "origin": {"kind": "mean", "ids": [0, 2]},
        }
    }
    with_fallback = parse_frame_rules(raw)["airplane"]
    points9, kp9 = _shape("airplane", 4)
    assert 9 in kp9
    bad = dict(kp9)
    bad[3], bad[5] = kp9[0] + 0.2 * (kp9[2] - kp9[0]), kp9[0] + 0.7 * (kp9[2] - kp9[0])
    R = frame_rotation(with_fallback, bad, points9)
    assert R[:, 1] @ np.array([0.0, 1.0, 0.0]) > 0.8


def test_malformed_rules_are_refused(tmp_path):
    with pytest.raises(ValueError, match="'knife'.*axis must be"):
        parse_frame_rules({"knife": {"primary": {"axis": "w", "from": [1], "to": [0]}, "secondary": {"axis": "x", "from": [1], "to": [2]}, "origin": {"kind": "mean", "ids": [0]}}})
    with pytest.raises(ValueError, match="unknown axis rule keys"):
        parse_frame_rules({"mug": {"primary": {"axis": "y", "from": [4], "to": [0], "speed": 1}, "secondary": {"axis": "z", "from": [8], "to": [0]}, "origin": {"kind": "mean", "ids": [0]}}})
    with pytest.raises(ValueError, match="no frame rule"):
        frame_rule("teapot")
    bad = tmp_path / "rules.yaml"
    bad.write_text("airplane: [unclosed")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_frame_rules(str(bad))


def test_knife_frame_needs_the_cloud():
    points, kp = _shape("knife", 2)
    with pytest.raises(FrameError, match="points"):
        frame_rotation(frame_rule("knife"), kp)


@pytest.mark.parametrize("category", CATEGORIES)
def test_pick_and_place_round_trip(category):
    rule = frame_rule(category)
    points, kp = _shape(category, 21)
    grasp = make_transform(random_transform(99)[:3, :3], kp[rule.primary.end[0]] * 0.5 + kp[rule.primary.start[0]] * 0.5)
    imitation = OneShotImitation(rule, Demo(points, grasp), FixedKeypoints(kp))
    for seed in range(5):
        T = random_transform(seed)
        moved_points, moved_kp = _moved(T, points, kp)
        pick = imitation.pick_pose(moved_points, FixedKeypoints(moved_kp))
        np.testing.assert_allclose(pick.pose, T @ grasp, atol=1e-9)
        T2 = random_transform(100 + seed)
        target_points, target_kp = _moved(T2, points, kp)
        place = imitation.place_pose(target_points, FixedKeypoints(target_kp))
        # the held object moves by place @ inv(pick): it lands exactly on the target pose
        np.testing.assert_allclose(place.pose @ np.linalg.inv(pick.pose) @ T, T2, atol=1e-9)
        assert pick.seconds >= 0 and place.seconds >= 0


def test_approach_pose_backs_off_along_the_hand_axis():
    grasp = random_transform(5)
    pre = approach_pose(grasp, 0.1)
    np.testing.assert_allclose(pre[:3, :3], grasp[:3, :3])
    np.testing.assert_allclose(pre[:3, 3], grasp[:3, 3] - 0.1 * grasp[:3, 2])


class _PermutedDetector:
    """Returns the annotated keypoints in a scrambled channel order, plus noise channels."""

    def __init__(self, order):
        self.order = order

    def detect(self, points):
        P = np.asarray(points)
        return P[self.order]


def test_detector_channels_are_named_on_the_demo():
    points, kp = _shape("airplane", 8)
    ids = frame_rule("airplane").required_ids
    # channel c returns the cloud point nearest annotated keypoint ids_perm[c]
    perm = [5, 0, 3, 2]
    order = [int(np.argmin(np.linalg.norm(points - kp[i], axis=1))) for i in perm] + [10]
    source = DetectorKeypoints.name_channels(_PermutedDetector(order), points, kp, ids)
    assert source.channel_of == {5: 0, 0: 1, 3: 2, 2: 3}
    with pytest.raises(FrameError, match="lacks"):
        DetectorKeypoints.name_channels(_PermutedDetector(order), points, {0: kp[0]}, ids)
    with pytest.raises(FrameError, match="channels"):
        DetectorKeypoints.name_channels(_PermutedDetector(order[:2]), points, kp, ids)


def test_flat_side_signed_away_from_where_the_part_hangs():
    from useek.manipulation.frames import parse_frame_rules

    rules = parse_frame_rules(
        {
            "blade": {
                "primary": {"axis": "y", "kind": "keypoints", "from": [1], "to": [0]},
                "secondary": {"axis": "z", "kind": "flat_side", "near": [0, 2], "radius": 0.5, "sign_away_beyond": [2]},
                "origin": {"kind": "keypoint", "ids": [1]},
            }
        }
    )
    rng = np.random.default_rng(0)
    # a flat plate in the y-z plane hanging toward -z below the handle line (y axis)
    blade = np.stack([np.zeros(400), rng.uniform(0.0, 1.0, 400), rng.uniform(-0.4, 0.05, 400)], axis=1)
    handle = np.stack([np.zeros(100), rng.uniform(-0.5, 0.0, 100), rng.uniform(-0.02, 0.02, 100)], axis=1)
    points = np.concatenate([blade, handle])
    kp = {0: np.array([0.0, 1.0, 0.0]), 1: np.array([0.0, -0.5, 0.0]), 2: np.array([0.0, 0.0, 0.0])}
    for seed in range(4):
        T = random_transform(seed)
        moved, mkp = _moved(T, points, kp)
        R = frame_rotation(rules["blade"], mkp, moved)
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-9)  # z points away from the hanging plate
    with pytest.raises(ValueError, match="one sign cue"):
        parse_frame_rules({"x": {"primary": {"axis": "y", "from": [1], "to": [0]}, "secondary": {"axis": "z", "kind": "flat_side", "near": [0, 2]}, "origin": {"kind": "keypoint", "ids": [1]}}})
