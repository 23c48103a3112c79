"""The closed loop in episodes: a forced slip in the hand is corrected (and the same episode fails
open loop), the teleport protocol scores the commanded place, and ``useek place`` on a recorded
look gives the place the episode computed."""

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("pybullet")

from useek.geometry.transforms import axis_angle_to_matrix, make_transform  # noqa: E402

SLIP = 0.35  # rad, about the fingers' closing axis


@pytest.fixture(scope="module")
def guitars(tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("closed_loop_guitars")
    generate_dataset("guitar", 10, root, seed=3, workers=1, progress=False)
    return root


def _run_with_slip(root, out, closed: bool, monkeypatch, estimate: str = "detect"):
    """One oracle guitar episode whose object is turned in the hand by SLIP right after the lift."""
    from useek.sim import episode
    from useek.sim.runner import plan_episodes, run_episodes, with_loop
    from useek.sim.scene import pose_to_pybullet

    original = episode.place_and_score

    def slipped(stage, grasp, lifted):
        c = stage.client
        hand, body = stage.panda.ee_pose(), stage.obj.pose(c)
        turn = make_transform(axis_angle_to_matrix(hand[:3, 1], SLIP))
        pivot = make_transform(None, hand[:3, 3]) @ turn @ make_transform(None, -hand[:3, 3])
        c.resetBasePositionAndOrientation(stage.obj.body, *pose_to_pybullet(pivot @ body))
        stage.scene.step(60)  # the closed fingers grip it again
        original(stage, grasp, lifted)

    monkeypatch.setattr(episode, "place_and_score", slipped)
    configs = with_loop(plan_episodes("guitar", "oracle", root, 1, seed=0), closed=closed)
    configs = [dataclasses.replace(c, execution=dataclasses.replace(c.execution, closed_loop=dataclasses.replace(c.execution.closed_loop, estimate=estimate))) for c in configs]
    run_episodes(configs, out, workers=1, progress=False)
    return json.loads((out / "episodes.jsonl").read_text().splitlines()[0])


@pytest.mark.parametrize("estimate", ["detect", "track"])
def test_a_slip_in_the_hand_is_corrected_and_fails_open_loop(guitars, tmp_path, monkeypatch, estimate):
    """Both estimates of the object in the hand see the slip: the oracle's own keypoints, and the
    cloud seen before the grasp registered onto the in-hand cloud."""
    closed = _run_with_slip(guitars, tmp_path / "closed", True, monkeypatch, estimate)
    assert closed["grasp_success"] and closed["overall_success"], closed
    first = closed["looks"][0]
    assert first["look"] == "lifted" and first["corrected"] and first["moved_rad"] == pytest.approx(SLIP, abs=0.05)
    assert closed["slip_carry_rad"] > 0.25 and closed["final_place_offset_rad"] < 0.05 and closed["place_source"] in ("lifted", "pre-place")
    if estimate == "track":
        return
    opened = _run_with_slip(guitars, tmp_path / "open", False, monkeypatch)  # negative control: the same episode, open loop
    assert opened["grasp_success"] and not opened["overall_success"] and opened["failure"].startswith("placed off target"), opened
    assert opened["looks"] == [] and opened["place_source"] == "grasp" and opened["rot_err_rad"] > 0.25


def test_the_teleport_protocol_scores_the_commanded_place(guitars):
    """A commanded place that is exact is placed; the same place 0.3 rad off is not."""
    from useek.sim.episode import EpisodeResult
    from useek.sim.grasping import ChosenGrasp, Lifted
    from useek.sim.instances import add_at
    from useek.sim.panda import Panda
    from useek.sim.placing import PlaceStage, teleport_and_score
    from useek.sim.runner import plan_episodes
    from useek.sim.scene import Scene, pose_to_pybullet
    from useek.sim.scoring import ground_truth_frame
    from useek.sim.tasks import UPRIGHT, task_spec, yaw

    cfg = plan_episodes("guitar", "oracle", guitars, 1, seed=0)[0]
    task = task_spec("guitar")
    initial = make_transform(yaw(0.7) @ UPRIGHT, [0.5, 0.1, 0.3])
    target = make_transform(yaw(-0.4) @ UPRIGHT, [0.45, -0.25, 0.3])

    def outcome(turn: float) -> EpisodeResult:
        with Scene() as scene:
            panda = Panda(scene)
            obj = add_at(scene, cfg, cfg.instance_model, target)
            wanted = (obj.world_keypoints(scene.client), obj.world_surface(scene.client))
            target_frame = ground_truth_frame(*wanted, "guitar")
            scene.client.resetBasePositionAndOrientation(obj.body, *pose_to_pybullet(initial))
            frame = ground_truth_frame(obj.world_keypoints(scene.client), obj.world_surface(scene.client), "guitar")
            off = make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), turn))
            pick = frame @ make_transform(None, [0.0, 0.0, 0.05])
            grasp = ChosenGrasp("neck", "nominal", pick, frame, target_frame @ off, None, np.zeros(7), [], [])
            result = EpisodeResult(0, cfg.instance_model, grasp_success=True, protocol="teleport")
            stage = PlaceStage(panda, scene, obj, cfg, task, _NoRecorder(), result, wanted, np.zeros((0, 3)), target, obj.world_surface(scene.client), (0, 0, 3))
            teleport_and_score(stage, grasp, Lifted(np.zeros(7), np.eye(4), initial))
            return result

    exact = outcome(0.0)
    assert exact.overall_success and exact.place_source == "teleported" and exact.pos_err_m < 1e-3, exact
    off = outcome(0.3)
    assert not off.overall_success and off.failure.startswith("placed off target") and off.rot_err_rad == pytest.approx(0.3, abs=0.02)


class _NoRecorder:
    def snap(self, *args):
        pass

    def phase(self, *args):
        pass


def test_useek_place_on_a_recorded_look_gives_the_episodes_place(guitars, tmp_path_factory):
    """A look recorded by an episode (frames of the held object, the joint state, the demo and the
    target cloud) through `useek place`, with no simulator: the same place the episode's closed
    loop computed from the same frames, and the robot filtered out of the held cloud."""
    from typer.testing import CliRunner

    from useek.cli import app
    from useek.sim.runner import plan_episodes, run_episodes, with_loop

    out = tmp_path_factory.mktemp("looks")
    look = out / "look"
    configs = [dataclasses.replace(c, record_look=str(look), perception="scene") for c in with_loop(plan_episodes("guitar", "useek", guitars, 1, seed=0))]
    run_episodes(configs, out, workers=1, progress=False)
    truth = json.loads((look / "truth.json").read_text())
    result = CliRunner().invoke(
        app,
        ["place", str(look / "held"), "--joints", str(look / "joint_state.json"), "--model", "guitar", "--rule", "guitar", "--demo", str(look / "demo" / "demo.json"),
         "--target", str(look / "target.ply"), "--out", str(out / "place.json"), "--html", str(out / "place.html"), "--no-masks"],
    )
    assert result.exit_code == 0, result.output
    placed = json.loads((out / "place.json").read_text())
    from useek.geometry.transforms import pose_error

    position, angle = pose_error(np.asarray(placed["place_pose"]), np.asarray(truth["episode_place"]))
    assert position < 0.005 and angle < 0.05, (position, angle)  # the same code on the same frames (depth rounded to 0.1 mm)
    np.testing.assert_allclose(placed["hand_pose"], truth["hand_pose"], atol=1e-6)
    assert placed["held"]["counts"]["off_robot"] < placed["held"]["counts"]["cropped"]
    ros = placed["place_pose_ros"]
    assert ros["frame_id"] == "world" and np.linalg.norm(ros["orientation_xyzw"]) == pytest.approx(1.0)
    assert (out / "place.html").stat().st_size > 1000
    bad = CliRunner().invoke(app, ["place", str(look / "held"), "--joints", str(look / "truth.json"), "--model", "guitar", "--rule", "guitar",
                                   "--demo", str(look / "demo" / "demo.json"), "--target", str(look / "target.ply")])
    assert bad.exit_code == 2 and "truth.json: expected an object with 'joints'" in " ".join(bad.output.split())


def test_benchmark_rows_per_loop_and_protocol():
    from useek.sim.benchmark import loop_variants

    assert [v[0] for v in loop_variants(["closed", "open"], ["executed", "teleport"])] == ["", "open loop", "teleport"]
    assert loop_variants(["open"], ["executed"]) == [("open loop", "-open-loop", False, "executed")]
    with pytest.raises(ValueError, match="loops must be among"):
        loop_variants(["half"], ["executed"])
    with pytest.raises(ValueError, match="protocols must be among"):
        loop_variants(["closed"], ["drop"])


def test_the_headline_table_puts_the_loops_and_protocols_side_by_side():
    from useek.sim.benchmark import headline_table, row_kind

    assert row_kind("useek (scene, open loop)") == ("useek (scene)", "open loop")
    assert row_kind("icp (teleport)") == ("icp", "teleport") and row_kind("oracle") == ("oracle", "")

    def row(grasp, overall, looking=None):
        return {"grasp_success": grasp, "overall_success": overall, "mean_reperception_s": looking}

    results = {"categories": {"knife": {"useek": row(0.6, 0.4, 0.05), "useek (open loop)": row(0.6, 0.3), "useek (teleport)": row(0.6, 0.5)}}}
    lines = headline_table(results)
    assert lines[0].startswith("| category | method | paper grasp / overall | closed loop grasp / overall | open loop grasp / overall | teleport")
    assert lines[2] == "| knife | useek | 0.93 / 0.85 | 0.60 / 0.40 | 0.60 / 0.30 | 0.60 / 0.50 | 0.050 |"


def test_the_failures_table_sets_the_loops_side_by_side_by_stage():
    from useek.sim.benchmark import failures_table

    def row(**failures):
        return {"grasp_success": 0.5, "overall_success": 0.5, "failures": {"none": 5, **failures}}

    results = {"categories": {"knife": {"useek": row(ik=2), "useek (open loop)": row(ik=15, **{"placed off target": 3, "timeout": 1}), "useek (teleport)": row(grasp=1)}}}
    lines = failures_table(results)
    assert lines[0] == "Failed episodes by stage (open loop / closed loop / teleport; the same episodes):"
    assert lines[2] == "| category | method | infeasible | grasp | ik | planning | dropped on the way | placed off target | other |"
    assert lines[4] == "| knife | useek | 0 / 0 / 0 | 0 / 0 / 1 | 15 / 2 / 0 | 0 / 0 / 0 | 0 / 0 / 0 | 3 / 0 / 0 | 1 / 0 / 0 |"
    assert failures_table({"categories": {"knife": {"useek": row(ik=2)}}}) == []  # one loop only: nothing to compare


def test_the_committed_manipulation_table_is_what_its_results_render():
    """docs/results/manipulation/table.md is rendered from results.json beside it (a number
    changed in the table alone, or in the README's copy, fails here or in test_docs)."""
    from pathlib import Path

    from useek.sim.benchmark import manipulation_table

    folder = Path(__file__).resolve().parents[2] / "docs" / "results" / "manipulation"
    results = json.loads((folder / "results.json").read_text())
    assert manipulation_table(results) == (folder / "table.md").read_text(), "run `useek sim table docs/results/manipulation/results.json`"


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda s: s.ExecutionSettings(joint_step=0), "joint_step must be positive"),
        (lambda s: s.IKSettings(restarts=-3), "restarts must be positive"),
        (lambda s: s.ContactSettings(finger_force=-60), "finger_force must be positive"),
        (lambda s: s.ContactSettings(finger_lateral_friction=-1), "finger_lateral_friction must be >= 0"),
        (lambda s: s.ClosedLoopSettings(cameras="ceiling"), "cameras must be one of"),
        (lambda s: s.ClosedLoopSettings(estimate="guess"), "estimate must be one of"),
        (lambda s: s.ClosedLoopSettings(max_slip_rad=-1), "max_slip_rad must be >= 0"),
    ],
)
def test_settings_refuse_values_that_would_fail_later(make, message):
    """Every settings object validates its fields when made (a zero joint step used to be
    accepted and raise an OverflowError mid-episode)."""
    from useek.sim import settings

    with pytest.raises(ValueError, match=message):
        make(settings)
