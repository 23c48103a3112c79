"""Simulation: the planner on a toy problem, camera unprojection, IK checked by FK, one real
PyBullet pick-and-place episode (oracle), and the runner's failure handling."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("pybullet")

from useek.geometry.transforms import make_transform  # noqa: E402
from useek.sim.planner import PlannerSettings, PlanningError, densify, edge_is_free, plan_path  # noqa: E402
from useek.sim.tasks import rotation_errors  # noqa: E402


def _wall_world(q: np.ndarray) -> bool:
    """2-D toy: a wall at x in [0.4, 0.6] with a gap at y in [0.8, 1.0]."""
    x, y = q
    return not (0.4 <= x <= 0.6 and y < 0.8)


def test_ompl_planner_goes_around_a_wall_through_its_gap():
    settings = PlannerSettings(time_limit=2.0, resolution=0.01, seed=3)
    result = plan_path([0.1, 0.1], [0.9, 0.1], _wall_world, [0, 0], [1, 1], settings)
    path = result.path
    np.testing.assert_allclose(path[0], [0.1, 0.1])
    np.testing.assert_allclose(path[-1], [0.9, 0.1])
    for a, b in zip(path[:-1], path[1:]):
        assert edge_is_free(a, b, _wall_world, 0.005)
    assert max(q[1] for q in path) >= 0.8  # it used the gap
    assert 0 < result.seconds < settings.time_limit + settings.simplify_time + 0.5
    again = plan_path([0.1, 0.1], [0.9, 0.1], _wall_world, [0, 0], [1, 1], settings).path
    assert len(again) == len(path) and all(np.array_equal(a, b) for a, b in zip(again, path))  # seeded: repeatable
    others = [plan_path([0.1, 0.1], [0.9, 0.1], _wall_world, [0, 0], [1, 1], PlannerSettings(time_limit=2.0, resolution=0.01, seed=k)).path for k in (4, 5, 6)]
    assert any(len(o) != len(path) or not all(np.array_equal(a, b) for a, b in zip(o, path)) for o in others)  # and the seed is the one used
    dense = densify(path, 0.02)
    assert all(np.abs(b - a).max() <= 0.02 + 1e-12 for a, b in zip(dense[:-1], dense[1:]))


def test_planner_refuses_blocked_problems_within_its_time_limit():
    import time

    with pytest.raises(PlanningError, match="start"):
        plan_path([0.5, 0.1], [0.9, 0.1], _wall_world, [0, 0], [1, 1])
    def walled_in(q: np.ndarray) -> bool:
        """The goal corner x, y > 0.7 is closed off by two walls 0.1 thick (more than the
        planner's edge-check resolution)."""
        x, y = q
        return not ((0.6 <= x <= 0.7 and y >= 0.6) or (0.6 <= y <= 0.7 and x >= 0.6))

    start = time.perf_counter()
    with pytest.raises(PlanningError, match="no path found within 0.5 s"):
        plan_path([0.1, 0.1], [0.9, 0.9], walled_in, [0, 0], [1, 1], PlannerSettings(time_limit=0.5))
    assert time.perf_counter() - start < 2.0
    with pytest.raises(ValueError, match="time_limit"):
        PlannerSettings(time_limit=0.0)
    with pytest.raises(ValueError, match="seed"):
        PlannerSettings(seed=0)


def test_panda_plans_around_a_box_without_touching_it():
    import pybullet as pb

    from useek.sim.panda import Panda
    from useek.sim.scene import Scene

    with Scene() as scene:
        panda = Panda(scene)
        down = np.diag([1.0, -1.0, -1.0])
        q_a = panda.inverse(make_transform(down, [0.45, -0.3, 0.12]))
        q_b = panda.inverse(make_transform(down, [0.45, 0.3, 0.12]))
        shape = scene.client.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.12, 0.05, 0.2])
        box = scene.client.createMultiBody(0, shape, -1, basePosition=[0.45, 0.0, 0.2])
        is_free = panda.collision_checker([scene.table, box])
        assert not edge_is_free(q_a, q_b, is_free, 0.04)  # the straight joint move hits the box
        panda.reset(q_a)
        path = panda.plan(q_b, [scene.table, box]).path
        np.testing.assert_allclose(path[-1], q_b)
        assert len(path) > 2
        # what the planner guarantees: every edge free at its own check resolution (the states
        # OMPL's motion validator checks)
        resolution = panda.settings.planner.resolution
        assert all(edge_is_free(a, b, is_free, resolution) for a, b in zip(path[:-1], path[1:]))


def test_cartesian_approach_stays_within_5_mm_of_the_straight_line():
    from useek.sim.panda import Panda
    from useek.sim.planner import densify
    from useek.sim.scene import Scene

    with Scene() as scene:
        panda = Panda(scene)
        goal = make_transform(np.diag([1.0, -1.0, -1.0]) @ make_transform(None)[:3, :3], [0.55, 0.1, 0.15])
        start_pose = goal @ make_transform(None, [0.0, 0.0, -0.12])  # 12 cm back along the approach axis
        q0 = panda.inverse(start_pose)
        path = panda.cartesian_path(q0, goal)
        a, b = start_pose[:3, 3], goal[:3, 3]
        u = (b - a) / np.linalg.norm(b - a)
        for q in densify(path, 0.02):  # what position control follows, between the IK waypoints too
            p = panda.forward(q)[:3, 3]
            off_line = (p - a) - ((p - a) @ u) * u
            assert np.linalg.norm(off_line) < 0.005
        assert np.linalg.norm(panda.forward(path[-1])[:3, 3] - b) < 0.005


def test_ik_keeps_collision_free_solutions_nearest_the_reference():
    import pybullet as pb

    from useek.sim.panda import IKError, Panda
    from useek.sim.scene import Scene

    with Scene() as scene:
        panda = Panda(scene)
        below = make_transform(np.diag([1.0, -1.0, -1.0]), [0.5, 0.0, -0.03])  # the hand inside the table
        panda.inverse(below)  # reachable ...
        with pytest.raises(IKError, match="in collision"):
            panda.inverse(below, is_free=panda.collision_checker([scene.table]))  # ... but not free
        goal = make_transform(np.diag([1.0, -1.0, -1.0]), [0.5, 0.1, 0.2])
        ref = panda.inverse(goal)
        again = panda.inverse(goal, near=ref)
        assert np.linalg.norm(again - ref) < 0.05
        # a ball as wide as the open fingers (8 cm): the hand touches it, lightly (about 1 mm)
        shape = scene.client.createCollisionShape(pb.GEOM_SPHERE, radius=0.0395)
        ball = scene.client.createMultiBody(0, shape, -1, basePosition=goal[:3, 3].tolist())
        assert not panda.collision_checker([ball])(ref)
        assert panda.collision_checker([], touching=[ball])(ref)
        scene.client.resetBasePositionAndOrientation(ball, (goal[:3, 3] + [0.0, 0.0, 0.01]).tolist(), [0, 0, 0, 1])
        assert not panda.collision_checker([], touching=[ball])(ref)  # 1 cm toward the palm: more than a touch


def test_rotation_errors_per_axis():
    from scipy.spatial.transform import Rotation

    target = make_transform(Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix())
    achieved = target @ make_transform(Rotation.from_euler("xyz", [0.1, -0.05, 0.02]).as_matrix())
    np.testing.assert_allclose(rotation_errors(achieved, target), [0.1, 0.05, 0.02], atol=1e-9)


def test_camera_cloud_lies_on_the_object_surface():
    from useek.sim.cameras import CameraSettings, corner_cameras, observe_body
    from useek.sim.scene import Scene

    with Scene() as scene:
        import pybullet as pb

        box = scene.client.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.05, 0.04, 0.03])
        visual = scene.client.createVisualShape(pb.GEOM_BOX, halfExtents=[0.05, 0.04, 0.03])
        body = scene.client.createMultiBody(0, box, visual, basePosition=[0.5, 0.0, 0.2])
        cloud = observe_body(scene.client, body, corner_cameras(), CameraSettings(width=160, height=120))
        local = np.abs(cloud - [0.5, 0.0, 0.2])
        # every point is on the box surface: inside it, and on one of its faces
        assert cloud.shape[0] > 200
        assert (local <= np.array([0.05, 0.04, 0.03]) + 1e-4).all()
        assert (np.abs(local - [0.05, 0.04, 0.03]).min(axis=1) < 1e-4).all()
        noisy = observe_body(scene.client, body, corner_cameras(), CameraSettings(width=160, height=120, dropout=0.5))
        assert 0.3 * cloud.shape[0] < noisy.shape[0] < 0.7 * cloud.shape[0]
    with pytest.raises(ValueError, match="dropout"):
        CameraSettings(dropout=1.5)


def test_inverse_kinematics_is_checked_by_forward_kinematics():
    from useek.sim.panda import IKError, Panda
    from useek.sim.scene import Scene

    with Scene() as scene:
        panda = Panda(scene)
        goal = make_transform(np.diag([1.0, -1.0, -1.0]), [0.5, 0.1, 0.2])
        q = panda.inverse(goal)
        reached = panda.forward(q)
        assert np.linalg.norm(reached[:3, 3] - goal[:3, 3]) < 0.005
        assert (q >= panda.lower - 1e-9).all() and (q <= panda.upper + 1e-9).all()
        with pytest.raises(IKError, match="inverse kinematics failed"):
            panda.inverse(make_transform(np.eye(3), [2.0, 0.0, 0.3]))  # out of reach


@pytest.fixture(scope="module")
def sim_data(tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("sim_data")
    generate_dataset("airplane", 12, root, seed=3, workers=1, progress=False)
    return root


def test_oracle_episode_picks_and_places(sim_data, tmp_path):
    from useek.sim.runner import plan_episodes, run_episodes

    configs = plan_episodes("airplane", "oracle", sim_data, 3, seed=0)
    configs[0] = dataclasses.replace(configs[0], record=str(tmp_path / "episode_0.gif"))
    import importlib.util

    rerun = importlib.util.find_spec("rerun") is not None
    configs[1] = dataclasses.replace(configs[1], record=str(tmp_path / "episode_1.png"), rerun=str(tmp_path / "episode_1.rrd") if rerun else None)
    configs[2] = dataclasses.replace(configs[2], observations=str(tmp_path / "observations" / "episode_2.npz"))
    summary = run_episodes(configs, tmp_path, workers=1, progress=False)
    records = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert len(records) == 3 and summary["episodes"] == 3
    assert set(records[0]) >= {"episode", "instance", "grasp_success", "overall_success", "pos_err_m", "rot_err_rad", "inference_s", "failure"}
    # with ground-truth keypoints most episodes pick and place
    assert summary["overall_success"] >= 2 / 3, records
    placed = [r for r in records if r["overall_success"]]
    assert all(r["pos_err_m"] <= 0.05 and r["grasp_success"] for r in placed)
    from PIL import Image

    with Image.open(tmp_path / "episode_0.gif") as gif:  # an animation of the whole episode
        assert gif.n_frames > 20 and gif.size == (320, 240)
    assert (tmp_path / "episode_1.png").stat().st_size > 10_000
    if rerun:  # the Rerun recording: the hand's path over simulated time, and each stage's name
        from rerun.chunk import RrdReader

        chunks = list(RrdReader(tmp_path / "episode_1.rrd").stream())
        assert {"/world/hand", "/world/hand_path", "/stage"} <= {c.entity_path for c in chunks}
        stages = [t for c in chunks if c.entity_path == "/stage" for t in c.to_record_batch().column("TextDocument:text").to_pylist()]
        assert len(stages) >= 4 and any("lift" in str(s) for s in stages), stages
    _check_saved_observations(tmp_path / "observations" / "episode_2.npz", records[2])


def _check_saved_observations(path, record) -> None:
    """The saved observations replay the episode: the clouds are the object's, in its true
    initial and target poses, and the demo's and ground-truth grasps are there."""
    from scipy.spatial import cKDTree

    saved = np.load(path)
    assert str(saved["instance"]) == record["instance"] and str(saved["category"]) == "airplane"
    cloud, target_cloud = saved["cloud"], saved["target_cloud"]
    assert cloud.shape == target_cloud.shape == saved["surface"].shape == saved["target_surface"].shape == (2048, 3) and np.isfinite(cloud).all()
    motion = saved["target"] @ np.linalg.inv(saved["initial"])
    moved = saved["surface"] @ motion[:3, :3].T + motion[:3, 3]
    for seen, surface in ((cloud, saved["surface"]), (target_cloud, saved["target_surface"]), (target_cloud, moved)):
        gaps = cKDTree(surface).query(seen)[0]
        assert np.median(gaps) < 0.005, np.median(gaps)  # the observed points lie on the object in its true poses
    names = sorted(k.split("/", 1)[1] for k in saved.files if k.startswith("demo_gripper/"))
    assert names and all(f"demo_cloud/{n}" in saved.files and f"truth_pick/{n}" in saved.files for n in names)


@pytest.mark.parametrize("category", ["guitar", "knife"])
def test_other_tasks_pick_and_place_with_the_oracle(category, tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset
    from useek.sim.runner import plan_episodes, run_episodes

    root = tmp_path_factory.mktemp(f"sim_{category}")
    generate_dataset(category, 10, root, seed=3, workers=1, progress=False)
    summary = run_episodes(plan_episodes(category, "oracle", root, 2, seed=0), tmp_path_factory.mktemp("out"), workers=1, progress=False)
    assert summary["overall_success"] >= 0.5, summary


def test_bodies_with_more_than_16_parts_collide_everywhere(sim_data):
    from useek.data.synthetic.dataset import load_procedural_parts
    from useek.sim.scene import Scene
    from useek.sim.tasks import UPRIGHT

    model = sorted(p.name for p in (sim_data / "meshes" / "02691156").iterdir())[0]
    parts, _ = load_procedural_parts(sim_data, "02691156", model)
    assert len(parts) > 16  # airplanes have fuselage sections, wings, engines, fin, tailplanes
    with Scene() as scene:
        obj = scene.add_procedural_object(sim_data, "airplane", model, make_transform(UPRIGHT, [0.5, 0.0, 0.3]))
        c = scene.client
        boxes = [c.getAABB(obj.body, link) for link in range(-1, c.getNumJoints(obj.body))]
        lo, hi = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
        verts = np.concatenate([p.vertices for p in parts]) @ UPRIGHT.T + [0.5, 0.0, 0.3]
        np.testing.assert_allclose(lo, verts.min(axis=0), atol=0.01)
        np.testing.assert_allclose(hi, verts.max(axis=0), atol=0.01)


def test_runner_records_crashes_and_timeouts(sim_data, tmp_path, monkeypatch):
    import time

    from useek.sim import runner
    from useek.sim.episode import EpisodeResult

    def flaky(cfg):
        if cfg.episode == 0:
            raise RuntimeError("simulated crash")
        if cfg.episode == 1:
            time.sleep(5)
        return EpisodeResult(cfg.episode, cfg.instance_model, grasp_success=True, overall_success=True, pos_err_m=0.01, rot_err_rad=0.01)

    monkeypatch.setattr(runner, "run_episode", flaky)
    configs = runner.plan_episodes("airplane", "oracle", sim_data, 3)
    summary = runner.run_episodes(configs, tmp_path, workers=1, time_limit=1.0, progress=False)
    records = {r["episode"]: r for r in map(json.loads, (tmp_path / "episodes.jsonl").read_text().splitlines())}
    assert "simulated crash" in records[0]["failure"]
    assert records[1]["failure"].startswith("timeout")
    assert records[2]["overall_success"] and records[2]["failure"] is None
    assert summary["overall_success"] == pytest.approx(1 / 3)
    assert summary["failures"] == {"error": 1, "none": 1, "timeout": 1}


def test_sim_evaluate_records_its_command_and_code_version(sim_data, tmp_path, monkeypatch):
    """``useek sim evaluate``'s summary.json is a report of its own: it opens with the command
    and the code version (what tests/test_docs.py asks of a committed report)."""
    from typer.testing import CliRunner

    from useek.cli import app
    from useek.sim import runner
    from useek.sim.episode import EpisodeResult

    monkeypatch.setattr(runner, "run_episode", lambda cfg: EpisodeResult(cfg.episode, cfg.instance_model, grasp_success=True, overall_success=False, pos_err_m=0.1, rot_err_rad=0.1))
    monkeypatch.setattr("sys.argv", ["useek", "sim", "evaluate", "--method", "oracle", "--episodes", "2"])
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["sim", "evaluate", "--method", "oracle", "--episodes", "2", "--data", str(sim_data), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary)[:3] == ["command", "code_version", "packages"]
    assert summary["command"] == "useek sim evaluate --method oracle --episodes 2" and summary["grasp_success"] == 1.0


def test_unknown_task_and_method(sim_data):
    from useek.manipulation.frames import frame_rule
    from useek.sim.methods import build_frame_method
    from useek.sim.tasks import task_spec

    with pytest.raises(ValueError, match="no manipulation task"):
        task_spec("teapot")
    with pytest.raises(ValueError, match="unknown manipulation method"):
        build_frame_method("magic", frame_rule("airplane"), np.zeros((10, 3)), np.eye(4), {})


def test_manipulation_table_shows_paper_numbers_and_failures():
    from useek.sim.benchmark import manipulation_table
    from useek.sim.runner import summarize

    records = [
        {"episode": 0, "grasp_success": True, "overall_success": True, "pos_err_m": 0.01, "rot_err_rad": 0.02, "inference_s": 0.2, "failure": None, "wall_s": 2.0},
        {"episode": 1, "grasp_success": False, "overall_success": False, "pos_err_m": None, "rot_err_rad": None, "inference_s": 0.2, "failure": "ik (front: ik)", "wall_s": 1.0},
    ]
    s = summarize(records)
    assert s["grasp_success"] == 0.5 and s["failures"] == {"ik": 1, "none": 1} and s["mean_pos_err_m"] == 0.01
    text = manipulation_table({"episodes": 2, "seed": 0, "categories": {"airplane": {"useek": s}}})
    # no slip measured in these records, no planning time: "-" and 0
    assert "| airplane | useek | 0.50 | 0.50 | 0.90 / 0.81 | 0.010 | 0.020 | 0.100 | - | 1.50 | 0.000 | - | -; -; - | ik 1 |" in text
    records[0].update(slip_carry_m=0.004, slip_carry_rad=0.05, pose_draws=3, planning_s=0.2, pick_offset_m=0.002, pick_offset_rad=0.1, place_offset_m=0.003, place_offset_rad=0.2)
    records[1].update(pose_draws=1, pick_offset_m=0.05, pick_offset_rad=1.5)
    s = summarize(records)
    assert s["pose_rejection_rate"] == pytest.approx(0.5) and s["median_slip_carry_rad"] == 0.05
    assert s["median_pick_offset_m"] == pytest.approx(0.026) and s["median_pick_offset_rad"] == pytest.approx(0.8)
    text = manipulation_table({"episodes": 2, "seed": 0, "episodes_kind": "feasible", "categories": {"airplane": {"useek": s}}})
    assert "| 0.100 | - | 1.50 | 0.100 | 4.0 / 0.050 | 26.0 / 0.800; 3.0 / 0.200; - | ik 1 |" in text and "rejected by the feasibility filter" in text and "airplane 0.50 (4 draws" in text


def test_sim_cli_refuses_bad_methods(tmp_path):
    from typer.testing import CliRunner

    from useek.cli import app

    runner = CliRunner()
    bad = runner.invoke(app, ["sim", "evaluate", "--method", "magic", "--out", str(tmp_path), "--episodes", "1"])
    assert bad.exit_code == 2 and "unknown method" in bad.output
    ndf = runner.invoke(app, ["sim", "evaluate", "--method", "ndf", "--out", str(tmp_path), "--episodes", "1"])
    assert ndf.exit_code == 2 and "--model" in ndf.output


def test_scanned_mugs_are_annotated_in_the_mug_frame(scanned_objects_root):
    from useek.sim.scanned import axes_rotation, declared_objects, load_scanned

    for front in ("+x", "-x"):
        R = axes_rotation("+z", front)
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    for name in declared_objects(base=scanned_objects_root, category="mug"):
        obj = load_scanned(scanned_objects_root, name)
        kp = obj.keypoints
        assert set(kp) == set(range(11))
        assert min(kp[i][1] for i in range(4)) > max(kp[i][1] for i in range(4, 8))  # rim above base (y up)
        assert kp[9][2] < min(kp[i][2] for i in range(8))  # the handle is at -z
        half = load_scanned(scanned_objects_root, name, scale=0.5)
        assert np.allclose(half.keypoints[9], 0.5 * kp[9], atol=0.004)
    with pytest.raises(ValueError, match="unknown scanned"):
        load_scanned(scanned_objects_root, "teapot")


@pytest.mark.slow
def test_scanned_mug_episode_runs(scanned_objects_root, tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset
    from useek.sim.runner import plan_episodes, run_episodes

    root = tmp_path_factory.mktemp("sim_mug")
    generate_dataset("mug", 6, root, seed=3, workers=1, progress=False)
    configs = plan_episodes("mug", "oracle", root, 3, seed=0, scanned_root=scanned_objects_root)
    assert [c.instance_model for c in configs] == ["blue_cup", "green_cup", "mug"]
    summary = run_episodes(configs, tmp_path_factory.mktemp("out"), workers=1, progress=False)
    assert summary["episodes"] == 3 and summary["grasp_success"] >= 1 / 3, summary
    with pytest.raises(ValueError, match="no declared objects of category 'airplane'"):
        plan_episodes("airplane", "oracle", root, 1, scanned_root=scanned_objects_root)


def test_perception_study_compares_methods_with_the_oracle(sim_data, tmp_path):
    from useek.sim.perception import PerceptionSettings, pose_error, run_perception_study, transfer_errors

    T = make_transform(np.eye(3), [0.0, 0.0, 0.0])
    U = make_transform(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), [0.03, 0.0, 0.04])
    assert np.allclose(pose_error(U, T), (0.05, np.pi / 2))
    results = run_perception_study(["airplane"], ["useek"], sim_data, tmp_path, PerceptionSettings(instances=2))
    rows = [json.loads(line) for line in (tmp_path / "rows.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and {r["observation"] for r in rows} == {"camera", "complete"}
    assert all(r["failure"] is not None or (r["pos_err_m"] >= 0 and 0 <= r["rot_err_rad"] <= np.pi + 1e-9) for r in rows)
    summary = results["categories"]["airplane"]
    assert {s["observation"] for s in summary} == {"camera", "complete"} and all(0 <= s["close_fraction"] <= 1 for s in summary)
    assert "| airplane | useek | camera |" in (tmp_path / "table.md").read_text()
    rule_ids = {"0", "2", "3", "5"}  # the airplane rule reads the nose, tail and wingtips
    assert all(set(r["keypoint_err_m"]) == rule_ids and all(e >= 0 for e in r["keypoint_err_m"].values()) for r in rows)
    for s in summary:
        errs = [r["keypoint_err_m"] for r in rows if r["observation"] == s["observation"]]
        assert s["median_keypoint_err_m"] == {sid: pytest.approx(float(np.median([e[sid] for e in errs]))) for sid in sorted(rule_ids, key=int)}
    assert all(set(r["axis_err_rad"]) == {"x", "y", "z"} for r in rows if r["failure"] is None)
    assert all(set(s["median_axis_err_rad"]) == {"x", "y", "z"} for s in summary)
    assert "keypoint error by id" in (tmp_path / "table.md").read_text()
    with pytest.raises(ValueError, match="oracle"):
        transfer_errors("airplane", ["oracle"], sim_data)


def test_keypoint_fit_method_recovers_the_motion_of_the_demo_object(sim_data):
    from useek.data.keypointnet import load_category
    from useek.geometry import apply_transform, random_transform
    from useek.manipulation.frames import frame_rule
    from useek.sim.methods import KeypointFitFrameMethod, build_frame_method

    shape = list(load_category(sim_data, "airplane", split="train", semantic_ids=None).shapes)[0]
    cloud = shape.points.astype(np.float64)
    truth = {int(s): cloud[i] for s, i in zip(shape.semantic_ids, shape.point_indices)}
    method = build_frame_method("useek-fit", frame_rule("airplane"), cloud, np.eye(4), truth)
    assert isinstance(method, KeypointFitFrameMethod) and np.array_equal(method.transfer.demo_frame, np.eye(4))
    for seed in range(3):
        T = random_transform(seed, translation_range=1.0)
        frame, seconds = method.frame(apply_transform(T, cloud), {})
        assert np.allclose(frame, T, atol=1e-4) and seconds > 0  # the demo object itself, moved


def test_declared_object_and_declared_task_run_an_oracle_episode(tmp_path_factory):
    """A generated mug mesh declared in a YAML object file (as a user's scan would be, with its
    keypoints written out) and the mug task overridden by a YAML task file run one oracle episode."""
    import yaml

    from useek.data.synthetic.dataset import generate_dataset, mesh_dir
    from useek.data.keypointnet import load_category
    from useek.sim.runner import plan_episodes
    from useek.sim.scanned import load_declarations
    from useek.sim.tasks import TASKS_FILE, load_tasks

    root = tmp_path_factory.mktemp("declared")
    generate_dataset("mug", 6, root, seed=3, workers=1, progress=False)
    model = sorted(s.model_id for s in load_category(root, "mug", split="test", semantic_ids=None).shapes)[0]
    folder = mesh_dir(root, "03797390", model)
    meta = json.loads((folder / "meta.json").read_text())
    objects = {"objects": [{
        "name": "my_mug", "category": "mug", "folder": str(folder), "visual": "mesh.obj", "collision": "mesh.obj",
        "up": "+y", "front": "+z", "keypoints": {int(k): v for k, v in meta["keypoints"].items()},
    }]}
    (root / "objects.yaml").write_text(yaml.safe_dump(objects))
    shipped = yaml.safe_load(TASKS_FILE.read_text())["mug"]
    task = {"mug": {**shipped, "initial": "yaw", "target_low": [0.45, -0.25, 0.06], "target_high": [0.46, -0.24, 0.07]}}
    (root / "tasks.yaml").write_text(yaml.safe_dump(task))
    assert load_declarations(root / "objects.yaml")["my_mug"].keypoints[9] == tuple(meta["keypoints"]["9"])
    assert load_tasks(root / "tasks.yaml")["mug"].target_low == (0.45, -0.25, 0.06)
    configs = plan_episodes("mug", "oracle", root, 1, seed=0, scanned_root=root, objects_file=root / "objects.yaml")
    configs = [dataclasses.replace(c, tasks_file=str(root / "tasks.yaml")) for c in configs]
    summary, record = _run_one_restoring_registries(configs, root / "out")
    assert record["instance"] == "my_mug" and summary["episodes"] == 1
    assert record["grasp_success"], record
    # the episode really runs the declared task: a target out of the arm's reach makes it fail
    (root / "far.yaml").write_text(yaml.safe_dump({"mug": {**task["mug"], "target_low": [1.6, 1.6, 0.06], "target_high": [1.61, 1.61, 0.07]}}))
    far = [dataclasses.replace(c, tasks_file=str(root / "far.yaml")) for c in configs]
    _, failed = _run_one_restoring_registries(far, root / "far")
    assert not failed["overall_success"] and failed["failure"], failed
    # bad declarations are refused, naming the problem
    bad = root / "bad.yaml"
    bad.write_text(yaml.safe_dump({"objects": [{**objects["objects"][0], "up": "+y", "front": "-y"}]}))
    with pytest.raises(ValueError, match=r"must be different axes"):
        load_declarations(bad)
    bad.write_text(yaml.safe_dump({"objects": [{**objects["objects"][0], "keypoints": "rule:teapot"}]}))
    with pytest.raises(ValueError, match=r"unknown rule 'rule:teapot'"):
        load_declarations(bad)
    bad.write_text(yaml.safe_dump({"mug": {**shipped, "target_base": [[1, 0, 0], [0, 2, 0], [0, 0, 1]]}}))
    with pytest.raises(ValueError, match=r"mug.target_base: expected a rotation name or a 3x3 rotation"):
        load_tasks(bad)
    bad.write_text(yaml.safe_dump({"mug": {**shipped, "grasps": [{"name": "g", "start": [0], "end": [1]}]}}))
    with pytest.raises(ValueError, match=r"grasps\[0\]: missing \['fraction'\]"):
        load_tasks(bad)


def test_a_new_category_runs_from_declared_files_only(tmp_path_factory):
    """A category with no procedural shapes, no task and no frame rule in the package ("cup"):
    two declared objects (the first is the demo), a declared task and a declared frame rule."""
    import yaml

    from useek.data.synthetic.dataset import generate_dataset, mesh_dir
    from useek.data.keypointnet import load_category
    from useek.manipulation.frames import RULES_FILE
    from useek.sim.runner import plan_episodes
    from useek.sim.tasks import TASKS_FILE

    root = tmp_path_factory.mktemp("cups")
    generate_dataset("mug", 6, root, seed=3, workers=1, progress=False)
    # the instance (cup1): the mug of the test above, narrow enough for the Panda's 8 cm hand
    instance = sorted(s.model_id for s in load_category(root, "mug", split="test", semantic_ids=None).shapes)[0]
    demo = sorted(s.model_id for s in load_category(root, "mug", split="train", semantic_ids=None).shapes)[0]
    models = [demo, instance]
    declared = []
    for i, m in enumerate(models):
        folder = mesh_dir(root, "03797390", m)
        kp = {int(k): v for k, v in json.loads((folder / "meta.json").read_text())["keypoints"].items()}
        declared.append({"name": f"cup{i}", "category": "cup", "folder": str(folder), "visual": "mesh.obj", "collision": "mesh.obj", "up": "+y", "front": "+z", "keypoints": kp})
    (root / "objects.yaml").write_text(yaml.safe_dump({"objects": declared}))
    (root / "tasks.yaml").write_text(yaml.safe_dump({"cup": {**yaml.safe_load(TASKS_FILE.read_text())["mug"], "initial": "yaw"}}))
    (root / "rules.yaml").write_text(yaml.safe_dump({"cup": yaml.safe_load(RULES_FILE.read_text())["mug"]}))
    empty = tmp_path_factory.mktemp("no_procedural")
    with pytest.raises(ValueError, match="no manipulation task for 'cup'"):
        from useek.sim.tasks import task_spec

        task_spec("cup")
    configs = plan_episodes("cup", "oracle", empty, 1, seed=0, scanned_root=root, objects_file=root / "objects.yaml")
    assert configs[0].demo_declared and configs[0].demo_model == "cup0" and configs[0].instance_model == "cup1"
    configs = [dataclasses.replace(c, tasks_file=str(root / "tasks.yaml"), rules_file=str(root / "rules.yaml")) for c in configs]
    summary, record = _run_one_restoring_registries(configs, root / "out")
    assert summary["episodes"] == 1 and record["instance"] == "cup1" and record["grasp_success"], record


def _run_one_restoring_registries(configs, out):
    """Run the episodes in-process, then restore the task and frame-rule registries that the
    episodes' declared files extended; returns the summary and the first episode record."""
    from useek.manipulation.frames import _USER_RULES
    from useek.sim.runner import run_episodes
    from useek.sim.tasks import TASKS

    saved = dict(TASKS)
    try:
        summary = run_episodes(configs, out, workers=1, progress=False)
    finally:
        TASKS.clear()
        TASKS.update(saved)
        _USER_RULES.clear()
    return summary, json.loads((out / "episodes.jsonl").read_text().splitlines()[0])


def test_keypoint_errors_are_distances_per_shared_id():
    from useek.sim.perception import keypoint_errors

    detected = {0: np.array([0.0, 0.0, 0.0]), 2: np.array([0.03, 0.04, 0.0]), 7: np.zeros(3)}
    truth = {0: np.array([0.0, 0.0, 0.01]), 2: np.zeros(3), 5: np.zeros(3)}
    assert keypoint_errors(detected, truth) == pytest.approx({"0": 0.01, "2": 0.05})


def test_axis_errors_name_the_axis_a_rotation_moves():
    from scipy.spatial.transform import Rotation

    from useek.sim.perception import axis_errors

    about_y = make_transform(Rotation.from_rotvec([0.0, 0.3, 0.0]).as_matrix(), [1.0, 2.0, 3.0])
    errs = axis_errors(about_y, np.eye(4))
    assert errs == pytest.approx({"x": 0.3, "y": 0.0, "z": 0.3}, abs=1e-7)


def test_a_place_demo_shows_the_demo_object_at_the_place_pose(tmp_path_factory, monkeypatch):
    """A method that learns the place from a demonstration (``needs_place_demo``) also gets the
    demo object observed at the task's demo place pose: the gripper moved with it by the demo's
    motion there, a cloud that this motion brings back onto the demo's own view, and both in the
    saved observations. Other methods' demos are built as before (the oracle's episode here)."""
    from scipy.spatial import cKDTree

    from useek.data.synthetic.dataset import generate_dataset
    from useek.geometry.transforms import invert_transform
    from useek.sim import methods
    from useek.sim.runner import plan_episodes, run_episodes
    from useek.sim.tasks import task_spec

    root = tmp_path_factory.mktemp("sim_knife_place_demo")
    generate_dataset("knife", 10, root, seed=3, workers=1, progress=False)
    seen = []

    def probe(demo):
        seen.append(demo)
        return methods._BUILDERS["oracle"](demo)

    monkeypatch.setitem(methods._BUILDERS, "place-probe", probe)
    monkeypatch.setattr(methods, "PLACE_DEMO_METHODS", ("place-probe",))
    out = tmp_path_factory.mktemp("out")
    configs = [dataclasses.replace(c, observations=str(out / "observations" / "episode_0.npz")) for c in plan_episodes("knife", "place-probe", root, 1, seed=0)]
    summary = run_episodes(configs, out, workers=1, progress=False)
    assert summary["episodes"] == 1 and len(seen) == 1
    demo, task = seen[0], task_spec("knife")
    motion = demo.place_gripper @ invert_transform(demo.gripper)  # demo pose -> place pose
    place = task.demo_place_pose()
    np.testing.assert_allclose(motion[:3, :3], place[:3, :3] @ task.demo_rotation.T, atol=1e-9)
    back = demo.place_cloud @ motion[:3, :3] + (-motion[:3, :3].T @ motion[:3, 3])
    assert np.median(cKDTree(demo.cloud).query(back)[0]) < 0.005  # the same knife, seen from other sides
    assert np.linalg.norm(demo.place_cloud.mean(axis=0) - place[:3, 3]) < 0.15
    saved = np.load(out / "observations" / "episode_0.npz")
    np.testing.assert_allclose(saved["demo_place_gripper/handle"], demo.place_gripper)
    np.testing.assert_allclose(saved["demo_place_cloud/handle"], demo.place_cloud, atol=1e-6)
    oracle = []
    monkeypatch.setitem(methods._BUILDERS, "oracle-probe", lambda d: oracle.append(d) or methods._BUILDERS["oracle"](d))
    run_episodes(plan_episodes("knife", "oracle-probe", root, 1, seed=0), tmp_path_factory.mktemp("out"), workers=1, progress=False)
    assert oracle[0].place_cloud is None and oracle[0].place_gripper is None


def test_the_demo_cache_key_tells_task_files_and_object_sets_apart():
    """A process that runs episodes with another task file, frame-rule file or declared object set
    must not reuse the demo made for the first; the episode's own instance, target and outputs
    share one demo."""
    from useek.sim.episode import EpisodeConfig, demo_cache_key
    from useek.sim.settings import ExecutionSettings

    base = EpisodeConfig("knife", "useek", "data", "demo", "a", "a", 0)
    same = [dataclasses.replace(base, instance_model="b", target_model="c", episode=7, record="x.png", observations="o.npz", spare_models=("d",))]
    for other in same:
        assert demo_cache_key(other) == demo_cache_key(base)
    differ = {
        "tasks_file": "tasks.yaml", "rules_file": "rules.yaml", "scanned_root": "scans", "scanned_scale": 0.5, "objects_file": "objects.yaml",
        "method": "icp", "seed": 1, "n_points": 1024, "model": "other-student", "perception": "scene", "execution": dataclasses.replace(ExecutionSettings(), grasp_perturbations=ExecutionSettings().grasp_perturbations + 1),
    }
    for name, value in differ.items():
        assert demo_cache_key(dataclasses.replace(base, **{name: value})) != demo_cache_key(base), name


def test_every_config_field_but_the_episodes_own_is_in_the_demo_key():
    """The key is derived from the config's fields: changing any field outside the episode's own
    (instance, target, poses, outputs, scoring) changes it, a field added later included."""
    from useek.sim.cameras import CameraSettings
    from useek.sim.demos import EPISODE_OWN_FIELDS
    from useek.sim.episode import EpisodeConfig, demo_cache_key
    from useek.sim.settings import ExecutionSettings

    # what may vary between episodes sharing one demo, pinned: a field moved out of the key must be argued for here
    # (rerun, like record: where this episode's recording is written, which the demo does not read)
    assert EPISODE_OWN_FIELDS == {"instance_model", "target_model", "episode", "record", "observations", "record_look", "rerun", "all_poses", "max_pose_draws", "spare_models", "protocol"}
    base = EpisodeConfig("knife", "useek", "data", "demo", "a", "a", 0)
    others = {
        str: "other", int: 5, float: 0.7, bool: True, CameraSettings: CameraSettings(depth_noise=0.001),
        ExecutionSettings: dataclasses.replace(ExecutionSettings(), joint_step=0.03),
    }
    for f in dataclasses.fields(EpisodeConfig):
        value = getattr(base, f.name)
        changed = {"perception": "scene", "protocol": "teleport", "ndf_settings": (1.0, 2.0, 3.0), "spare_models": ("z",), "model": "m"}.get(f.name)
        if changed is None:
            changed = others.get(type(value), "other")
        moved = dataclasses.replace(base, **{f.name: changed})
        if f.name in EPISODE_OWN_FIELDS:
            assert demo_cache_key(moved) == demo_cache_key(base), f.name
        else:
            assert demo_cache_key(moved) != demo_cache_key(base), f.name
