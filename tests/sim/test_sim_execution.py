"""Execution of pick and place: feasible episodes, the one grasp transfer, grasp candidates,
placement scoring (with negative controls) and an oracle episode per task."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pybullet")

from useek.geometry.transforms import make_transform  # noqa: E402


@pytest.fixture(scope="module")
def airplanes(tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("airplanes")
    generate_dataset("airplane", 12, root, seed=3, workers=1, progress=False)
    return root


def _instance(scene, root, pose):
    from useek.data.keypointnet import load_category

    model = sorted(s.model_id for s in load_category(root, "airplane", split="test", semantic_ids=None).shapes)[0]
    return scene.add_procedural_object(root, "airplane", model, pose)


def test_feasibility_accepts_only_executable_ground_truth_grasps(airplanes):
    from useek.sim.feasibility import HALF_TURN_Z, ground_truth_picks, grasp_is_executable, place_is_executable, sample_feasible_poses
    from useek.sim.panda import Panda
    from useek.sim.scene import Scene, lift_for
    from useek.sim.tasks import UPRIGHT, task_spec

    task = task_spec("airplane")
    with Scene() as scene:
        panda = Panda(scene)
        obj = _instance(scene, airplanes, make_transform(UPRIGHT, [0.5, 0.0, 0.1]))
        picks = ground_truth_picks(task.grasps, obj.world_keypoints(scene.client), UPRIGHT)
        assert [n for n, _ in picks] == ["front", "front (half turn)", "rear", "rear (half turn)"]
        np.testing.assert_allclose(picks[1][1], picks[0][1] @ HALF_TURN_Z)
        assert any(grasp_is_executable(panda, scene.table, obj.body, p, 0.1) for _, p in picks)  # upright, in reach
        from_below = picks[0][1] @ make_transform(np.diag([1.0, -1.0, -1.0]))  # the approach axis reversed: up
        assert from_below[2, 2] > 0.9 and not grasp_is_executable(panda, scene.table, obj.body, from_below, 0.1)
        assert not place_is_executable(panda, scene.table, make_transform(picks[0][1][:3, :3], [1.6, 0.0, 0.2]), 0.1)  # out of reach
        scene.release(obj)
        scene.client.removeBody(obj.body)

        far = make_transform(UPRIGHT, [1.5, 0.0, 0.1])  # beyond the arm's reach: never feasible
        add = lambda pose: _instance(scene, airplanes, pose)  # noqa: E731
        from useek.sim.feasibility import InfeasibleEpisode

        with pytest.raises(InfeasibleEpisode, match="no feasible"):
            sample_feasible_poses(scene, panda, task.grasps, lambda r: far, task.target_pose, add, np.random.default_rng(0), 0.1, 0.1, max_draws=2)
        unchecked = sample_feasible_poses(scene, panda, task.grasps, lambda r: far, task.target_pose, add, np.random.default_rng(0), 0.1, 0.1, check=False)
        assert unchecked.draws == 1 and unchecked.feasible_grasp is None and np.array_equal(unchecked.initial, far)

        vertices = np.concatenate([p.vertices for p in scene_parts(airplanes)])

        def draw(r):
            R = task.initial_rotation(r)
            return make_transform(R, task.initial_position(r, lift_for(vertices, R, 0.0)))

        poses = sample_feasible_poses(scene, panda, task.grasps, draw, task.target_pose, add, np.random.default_rng(1), 0.1, 0.1)
        # the accepted pose: its ground-truth grasp has a collision-free IK solution
        obj = add(poses.initial)
        name, pick = next(p for p in ground_truth_picks(task.grasps, obj.world_keypoints(scene.client), poses.initial[:3, :3]) if p[0] == poses.feasible_grasp)
        q = panda.inverse(pick, is_free=panda.collision_checker([scene.table], touching=[obj.body]))
        assert np.linalg.norm(panda.forward(q)[:3, 3] - pick[:3, 3]) < 0.005
        again = sample_feasible_poses(scene, panda, task.grasps, draw, task.target_pose, add, np.random.default_rng(1), 0.1, 0.1)
        assert np.array_equal(again.initial, poses.initial) and again.draws == poses.draws  # seeded


def scene_parts(root):
    from useek.data.categories import get_category
    from useek.data.keypointnet import load_category
    from useek.sim.scene import _procedural_parts

    model = sorted(s.model_id for s in load_category(root, "airplane", split="test", semantic_ids=None).shapes)[0]
    return _procedural_parts(str(root), get_category("airplane").class_id, model)[0]


def test_documented_imitation_and_the_simulator_give_the_same_pick(airplanes):
    from useek.data.keypointnet import load_category
    from useek.geometry import apply_transform, random_transform
    from useek.manipulation import Demo, OneShotImitation, frame_rule
    from useek.manipulation.imitation import DetectorKeypoints, FixedKeypoints
    from useek.sim.methods import build_frame_method

    shapes = list(load_category(airplanes, "airplane", split="train", semantic_ids=None).shapes)
    rule = frame_rule("airplane")

    def truth_of(shape, T):
        cloud = apply_transform(T, shape.points.astype(np.float64))
        return cloud, {int(s): cloud[i] for s, i in zip(shape.semantic_ids, shape.point_indices)}

    demo_cloud, demo_truth = truth_of(shapes[0], random_transform(0, translation_range=0.3))
    demo_gripper = make_transform(np.diag([1.0, -1.0, -1.0]), demo_cloud.mean(axis=0) + [0.0, 0.0, 0.05])
    new_cloud, new_truth = truth_of(shapes[1], random_transform(1, translation_range=0.3))
    # the oracle: ground-truth keypoints
    documented = OneShotImitation(rule, Demo(demo_cloud, demo_gripper), FixedKeypoints(demo_truth))
    simulated = build_frame_method("oracle", rule, demo_cloud, demo_gripper, demo_truth)
    frame, _ = simulated.frame(new_cloud, new_truth)
    np.testing.assert_array_equal(simulated.pick(new_cloud, frame)[0], documented.pick_pose(new_cloud, FixedKeypoints(new_truth)).pose)
    # useek: the shipped student, channels named on the demo
    simulated = build_frame_method("useek", rule, demo_cloud, demo_gripper, demo_truth)
    from useek.detector import Detector

    source = DetectorKeypoints.name_channels(Detector.load("airplane", category="airplane"), demo_cloud, demo_truth, rule.required_ids)
    documented = OneShotImitation(rule, Demo(demo_cloud, demo_gripper), source)
    frame, _ = simulated.frame(new_cloud, {})
    pick = documented.pick_pose(new_cloud, source)
    np.testing.assert_array_equal(simulated.pick(new_cloud, frame)[0], pick.pose)
    # the place of an executed (here: half-turned) grasp brings the object frame to the target
    from useek.sim.feasibility import HALF_TURN_Z

    executed = type(pick)(pick.pose @ HALF_TURN_Z, pick.frame, 0.0)
    target_cloud = apply_transform(random_transform(2, translation_range=0.3), new_cloud)
    place = documented.place_pose(target_cloud, source, executed)
    object_in_hand = np.linalg.inv(executed.pose) @ executed.frame
    np.testing.assert_allclose(place.pose @ object_in_hand, place.frame, atol=1e-9)


def test_grasp_candidates_are_the_grasp_its_twin_then_small_seeded_perturbations():
    from useek.geometry.transforms import rotation_angle
    from useek.sim.episode import grasp_candidates
    from useek.sim.feasibility import HALF_TURN_Z
    from useek.sim.settings import ExecutionSettings

    pick = make_transform(np.diag([1.0, -1.0, -1.0]), [0.5, 0.0, 0.2])
    s = ExecutionSettings(grasp_perturbations=6)
    cands = grasp_candidates(pick, s, np.random.default_rng(0))
    assert [c[0] for c in cands] == ["nominal", "half turn"] + [f"perturbed {k}" for k in range(1, 7)]
    np.testing.assert_array_equal(cands[0][1], pick)
    np.testing.assert_allclose(cands[1][1], pick @ HALF_TURN_Z)
    for k, (_, pose) in enumerate(cands[2:]):
        local = np.linalg.inv(cands[k % 2][1]) @ pose
        assert abs(local[0, 3]) < 1e-12 and np.abs(local[1:3, 3]).max() <= s.perturbation_shift
        assert 0 < rotation_angle(local[:3, :3]) <= s.perturbation_angle + 1e-12
        np.testing.assert_allclose(local[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)  # turned about the approach axis only
    again = grasp_candidates(pick, s, np.random.default_rng(0))
    assert all(np.array_equal(a[1], b[1]) for a, b in zip(cands, again))
    with pytest.raises(ValueError, match="cartesian_step"):
        ExecutionSettings(cartesian_step=0.0)


def test_grasp_offset_is_distance_and_angle_up_to_the_grippers_half_turn():
    from useek.geometry.transforms import axis_angle_to_matrix
    from useek.sim.feasibility import HALF_TURN_Z, grasp_offset

    reference = make_transform(np.diag([1.0, -1.0, -1.0]), [0.5, 0.0, 0.2])
    assert grasp_offset(reference, reference) == pytest.approx((0.0, 0.0), abs=1e-7)
    assert grasp_offset(reference @ HALF_TURN_Z, reference) == pytest.approx((0.0, 0.0), abs=1e-7)  # the same grasp
    tilted = reference @ make_transform(axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), 0.3), [0.03, 0.0, 0.04])
    assert grasp_offset(tilted, reference) == pytest.approx((0.05, 0.3))
    turned = reference @ make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), np.pi / 2))
    assert grasp_offset(turned, reference)[1] == pytest.approx(np.pi / 2)  # a quarter turn is as far as it gets
    flipped = reference @ make_transform(axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), np.pi))
    assert grasp_offset(flipped, reference)[1] == pytest.approx(np.pi)  # approaching from the other side
    with pytest.raises(ValueError, match="4x4"):
        grasp_offset(np.eye(3), reference)


def test_placement_scoring_rejects_a_wrong_frame():
    from useek.sim.episode import EpisodeResult, score_placement
    from useek.sim.tasks import UPRIGHT, task_spec

    def about_up(angle: float) -> np.ndarray:  # canonical y is up
        c, s = np.cos(angle), np.sin(angle)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    task = task_spec("airplane")
    rng = np.random.default_rng(0)
    keypoints = {0: np.array([0.0, 0.0, -0.3]), 2: np.array([0.0, 0.05, 0.35]), 3: np.array([-0.3, 0.0, 0.1]), 5: np.array([0.3, 0.0, 0.1])}
    surface = rng.normal(size=(300, 3)) * [0.3, 0.05, 0.3]

    def moved(T):
        return {k: T[:3, :3] @ v + T[:3, 3] for k, v in keypoints.items()}, surface @ T[:3, :3].T + T[:3, 3]

    target = make_transform(UPRIGHT, [0.5, -0.2, 0.25])
    cases = {
        "on target": (target, True),
        "4 cm off": (make_transform(None, [0.04, 0.0, 0.0]) @ target, True),
        "6 cm off": (make_transform(None, [0.06, 0.0, 0.0]) @ target, False),
        "turned 0.15 rad": (target @ make_transform(about_up(0.15)), True),  # about the body's up axis
        "turned 0.25 rad": (target @ make_transform(about_up(0.25)), False),
        "upside down": (target @ make_transform(np.diag([1.0, -1.0, -1.0])), False),
    }
    for name, (achieved, ok) in cases.items():
        result = EpisodeResult(0, "x", grasp_success=True)
        score_placement(*moved(achieved), moved(target), task, "airplane", result)
        assert result.overall_success is ok, name
        assert (result.failure is None) if ok else result.failure.startswith("placed off target"), name


def test_a_dropped_object_is_scored_dropped(airplanes):
    """Negative control: an object that leaves the hand and falls to the table is "dropped on the
    way" (not "placed off target", which scoring its fallen frame would give), and an object
    lying exactly at the target with no finger on it is not a success either."""
    from useek.sim.episode import EpisodeResult, score_at_place_pose
    from useek.sim.panda import Panda
    from useek.sim.scene import Scene
    from useek.sim.tasks import UPRIGHT, task_spec

    task = task_spec("airplane")
    target_pose = make_transform(UPRIGHT, [0.5, -0.25, 0.25])
    with Scene() as scene:
        panda = Panda(scene)
        obj = _instance(scene, airplanes, target_pose)
        target = (obj.world_keypoints(scene.client), obj.world_surface(scene.client))
        scene.release(obj)
        scene.step(240)  # one second: it falls onto the table
        fallen_z = obj.pose(scene.client)[2, 3]
        contacts = panda.finger_contacts(obj.body)
        fallen = (obj.world_keypoints(scene.client), obj.world_surface(scene.client))
    assert contacts == 0 and fallen_z < target_pose[2, 3] - 0.1, (contacts, fallen_z)  # it really fell

    def outcome(finger_contacts: int, achieved) -> EpisodeResult:
        result = EpisodeResult(0, "x", grasp_success=True)
        score_at_place_pose(finger_contacts, *achieved, target, task, "airplane", result)
        return result

    dropped = outcome(contacts, fallen)
    assert not dropped.overall_success and dropped.failure == "dropped on the way"
    assert dropped.pos_err_m is None  # a dropped object is not scored
    still_held = outcome(1, fallen)  # the same pose with a finger on it is scored, and far off
    assert not still_held.overall_success and still_held.failure.startswith("placed off target")
    assert still_held.pos_err_m > 0.1
    at_target = outcome(0, target)
    assert not at_target.overall_success and at_target.failure == "dropped on the way"
    assert outcome(1, target).overall_success  # the control: held at the target it is a success


@pytest.mark.slow
@pytest.mark.parametrize(("category", "episodes"), [("airplane", 3), ("guitar", 3), ("knife", 3), ("mug", 6)])
def test_oracle_episodes_succeed_on_every_task(category, episodes, tmp_path_factory):
    """With a fixed seed, oracle episodes of every task pick and place (feasible poses, OMPL,
    Cartesian moves, the tuned contact model and the closed loop): at least two of three. A
    success either held the object within 0.2 rad of the grasp, or executed a place that a look
    at the held object corrected, to within 0.1 rad of the exact place for where the object
    really sat in the hand. The mug gets six
    episodes: its oracle places 0.72 of the main table's 100, and on a second CPU its three
    episodes placed one (a draw with no feasible pose, a 0.25 rad tilt), so three are too few
    to tell a broken task from an unlucky seed."""
    import json

    from useek.data.synthetic.dataset import generate_dataset
    from useek.sim.runner import plan_episodes, run_episodes

    root = tmp_path_factory.mktemp(f"oracle_{category}")
    # most procedural mugs are wider than the open fingers (8 cm): 20 shapes give spare test mugs
    generate_dataset(category, 20 if category == "mug" else 10, root, seed=3, workers=1, progress=False)
    out = tmp_path_factory.mktemp("out")
    summary = run_episodes(plan_episodes(category, "oracle", root, episodes, seed=0), out, workers=1, progress=False)
    records = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert summary["overall_success"] >= 2 / 3, records
    for r in records:
        if r["overall_success"]:
            assert r["pose_draws"] >= 1 and r["candidate"] is not None, r
            assert r["slip_carry_rad"] < 0.2 or r["place_source"] in ("lifted", "pre-place"), r
            assert r["final_place_offset_m"] < 0.01 and r["final_place_offset_rad"] < 0.1, r
            # the oracle's grasp is the scripted one up to its frame rule (here 0 to 3.2 cm, under 0.07 rad)
            assert r["pick_offset_m"] < 0.05 and r["pick_offset_rad"] < 0.2, r
            # and its place is the exact one up to the same rule (here under 0.06 rad, all of it the knife's cloud-read roll)
            assert r["place_offset_m"] < 0.01 and r["place_offset_rad"] < 0.1, r
