"""Simulation: the planner on a toy problem, camera unprojection, IK checked by FK, one real
PyBullet pick-and-place episode (oracle), and the runner's failure handling."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("pybullet")

from useek.geometry.transforms import make_transform  # noqa: E402
from useek.sim.planner import PlannerSettings, PlanningError, densify, edge_is_free, rrt_connect  # noqa: E402
from useek.sim.tasks import rotation_errors  # noqa: E402


def _wall_world(q: np.ndarray) -> bool:
    """2-D toy: a wall at x in [0.4, 0.6] with a gap at y in [0.8, 1.0]."""
    x, y = q
    return not (0.4 <= x <= 0.6 and y < 0.8)


def test_rrt_connect_goes_around_a_wall():
    path = rrt_connect([0.1, 0.1], [0.9, 0.1], _wall_world, [0, 0], [1, 1], PlannerSettings(step=0.1, resolution=0.01, seed=3))
    np.testing.assert_allclose(path[0], [0.1, 0.1])
    np.testing.assert_allclose(path[-1], [0.9, 0.1])
    for a, b in zip(path[:-1], path[1:]):
        assert edge_is_free(a, b, _wall_world, 0.01)
    assert max(q[1] for q in path) >= 0.8  # it used the gap
    dense = densify(path, 0.02)
    assert all(np.abs(b - a).max() <= 0.02 + 1e-12 for a, b in zip(dense[:-1], dense[1:]))


def test_rrt_connect_refuses_blocked_problems():
    with pytest.raises(PlanningError, match="start"):
        rrt_connect([0.5, 0.1], [0.9, 0.1], _wall_world, [0, 0], [1, 1])
    closed = lambda q: not (0.4 <= q[0] <= 0.6)  # noqa: E731 - no gap at all
    with pytest.raises(PlanningError, match="no path"):
        rrt_connect([0.1, 0.1], [0.9, 0.1], closed, [0, 0], [1, 1], PlannerSettings(max_iterations=200))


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
        with pytest.raises(IKError):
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
    configs[1] = dataclasses.replace(configs[1], record=str(tmp_path / "episode_1.png"))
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
    assert "| airplane | useek | 0.50 | 0.50 | 0.90 / 0.81 | 0.010 | 0.020 | 0.100 | 1.50 | ik 1 |" in text


def test_sim_cli_refuses_bad_methods(tmp_path):
    from typer.testing import CliRunner

    from useek.cli import app

    runner = CliRunner()
    bad = runner.invoke(app, ["sim", "evaluate", "--method", "magic", "--out", str(tmp_path), "--episodes", "1"])
    assert bad.exit_code == 2 and "unknown method" in bad.output
    ndf = runner.invoke(app, ["sim", "evaluate", "--method", "ndf", "--out", str(tmp_path), "--episodes", "1"])
    assert ndf.exit_code == 2 and "--model" in ndf.output


def test_scanned_mugs_are_annotated_in_the_mug_frame(scanned_objects_root):
    from useek.sim.scanned import SCANNED_MUGS, canonical_rotation, load_scanned

    for sign in (-1.0, 1.0):
        R = canonical_rotation(sign)
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    for name in SCANNED_MUGS:
        obj = load_scanned(scanned_objects_root, name)
        kp = obj.keypoints
        assert set(kp) == set(range(11))
        assert min(kp[i][1] for i in range(4)) > max(kp[i][1] for i in range(4, 8))  # rim above base (y up)
        assert kp[9][2] < min(kp[i][2] for i in range(8))  # the handle is at -z
        half = load_scanned(scanned_objects_root, name, scale=0.5)
        assert np.allclose(half.keypoints[9], 0.5 * kp[9], atol=0.004)
    with pytest.raises(ValueError, match="unknown scanned"):
        load_scanned(scanned_objects_root, "teapot")


def test_scanned_mug_episode_runs(scanned_objects_root, tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset
    from useek.sim.runner import plan_episodes, run_episodes

    root = tmp_path_factory.mktemp("sim_mug")
    generate_dataset("mug", 6, root, seed=3, workers=1, progress=False)
    configs = plan_episodes("mug", "oracle", root, 3, seed=0, scanned_root=scanned_objects_root)
    assert [c.instance_model for c in configs] == ["blue_cup", "green_cup", "mug"]
    summary = run_episodes(configs, tmp_path_factory.mktemp("out"), workers=1, progress=False)
    assert summary["episodes"] == 3 and summary["grasp_success"] >= 1 / 3, summary
    with pytest.raises(ValueError, match="mug task"):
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
    assert isinstance(method, KeypointFitFrameMethod) and np.array_equal(method.demo_frame(), np.eye(4))
    for seed in range(3):
        T = random_transform(seed, translation_range=1.0)
        frame, seconds = method.frame(apply_transform(T, cloud), {})
        assert np.allclose(frame, T, atol=1e-4) and seconds > 0  # the demo object itself, moved
