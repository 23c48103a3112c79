"""The command line's error boundary: a bad input ends in one line that names the file and the field,
with exit code 2, and no traceback (``useek.cli.main``); nothing is written before every check
passed; a used recording folder, a coarse depth scale and unusable output paths are refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet")


def run(argv, capsys) -> tuple[int, str]:
    from useek.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main([str(a) for a in argv])
    captured = capsys.readouterr()
    text = " ".join((captured.out + captured.err).split())
    return exit_info.value.code, text


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One recorded airplane scene and its demo (`useek sim record`, no distractors)."""
    from useek.data.synthetic.dataset import generate_dataset
    from useek.sim.scene_keypoints import record_scenes

    data = tmp_path_factory.mktemp("cli_errors_data")
    generate_dataset("airplane", 10, data, seed=3, workers=1, progress=False)
    out = tmp_path_factory.mktemp("cli_errors_rec") / "airplane"
    record_scenes("airplane", data, out, 2, distractors=0)
    return data, out


def _demo(tmp_path: Path, recorded_out: Path, **changes) -> Path:
    demo = json.loads((recorded_out / "demo" / "demo.json").read_text())
    demo.update(changes)
    demo["frames"] = str(recorded_out / "demo")
    path = tmp_path / "demo.json"
    path.write_text(json.dumps(demo))
    return path


def _grasp(recorded_out, demo, *extra):
    return ["grasp", recorded_out / "scene_0000", "--model", "airplane", "--rule", "airplane", "--demo", demo, *extra]


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("5", "demo.json: expected a JSON dict, got int"),
        ({"keypoints": [[0, 0, 0]]}, "demo.json: keypoints: expected an object semantic id -> [x, y, z], got list"),
        ({"keypoints": {"nose": [0, 0, 0]}}, "demo.json: keypoints: key 'nose' is not a semantic id"),
        ({"near": [0.5, 0.1]}, "demo.json: near: expected [x, y, z] (three finite numbers), got [0.5, 0.1]"),
        ({"gripper_pose": [[1, 0], [0, 1]]}, "demo.json: gripper_pose: expected a 4x4 matrix"),
    ],
)
def test_a_malformed_demo_is_named_field_and_file(recorded, tmp_path, capsys, content, message):
    _, out = recorded
    path = tmp_path / "demo.json"
    if isinstance(content, str):
        path.write_text(content)
    else:
        path = _demo(tmp_path, out, **content)
    code, text = run(_grasp(out, path, "--no-masks"), capsys)
    assert code == 2 and message in text and "Traceback" not in text, text


def test_outputs_that_cannot_be_written_are_refused_before_any_work(recorded, tmp_path, capsys):
    _, out = recorded
    demo = _demo(tmp_path, out)
    (tmp_path / "afile").write_text("x")
    code, text = run(_grasp(out, demo, "--out", tmp_path / "afile" / "x.json"), capsys)
    assert code == 2 and "--out:" in text and "afile is a file" in text
    (tmp_path / "view").mkdir()
    code, text = run(_grasp(out, demo, "--out", tmp_path / "grasp.json", "--html", tmp_path / "view"), capsys)
    assert code == 2 and "--html:" in text and "is a folder, not a file" in text
    assert not (tmp_path / "grasp.json").exists()  # nothing written before every check passed
    code, text = run(_grasp(out, demo, "--out", tmp_path / "grasp.json"), capsys)
    assert code == 0 and json.loads((tmp_path / "grasp.json").read_text())["pick_pose"]


def test_a_recording_is_not_mixed_with_an_old_one(recorded, tmp_path, capsys):
    data, _ = recorded
    target = tmp_path / "rec"
    args = ["sim", "record", target, "--category", "airplane", "--scenes", "2", "--distractors", "0", "--data", data]
    assert run(args, capsys)[0] == 0 and (target / "scene_0001").is_dir()
    code, text = run(args[:6] + ["1"] + args[7:], capsys)
    assert code == 2 and "already holds a recording" in text and "--overwrite" in text
    code, _ = run([*args[:6], "1", *args[7:], "--overwrite"], capsys)
    assert code == 0 and (target / "scene_0000").is_dir() and not (target / "scene_0001").exists()  # no stale scene left
    (tmp_path / "afile").write_text("x")
    code, text = run(["sim", "record", tmp_path / "afile", "--category", "airplane", "--data", data], capsys)
    assert code == 2 and "afile is a file" in text
    code, text = run(["sim", "record", tmp_path / "coarse", "--category", "airplane", "--data", data, "--depth-scale", "0.5"], capsys)
    assert code == 2 and "depth scale 0.5" in text and "coarser than 1 mm" in text


def test_an_object_of_coincident_points_is_named(tmp_path, capsys):
    folder = tmp_path / "objects"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(5):
        np.save(folder / f"ok{i}.npy", rng.normal(size=(300, 3)))
    np.save(folder / "flat.npy", np.ones((300, 3)))
    code, text = run(["pipeline", "--objects", folder, "--name", "blobs", "--out", tmp_path / "run", "--teacher-epochs", "1"], capsys)
    assert code == 2 and "flat.npy: all its points coincide" in text, text


def test_any_failure_is_one_line_and_debug_shows_the_traceback(capsys, monkeypatch):
    from useek.cli import keypoints

    def broken(*args, **kwargs):
        raise RuntimeError("something inside went wrong")

    monkeypatch.setattr("useek.detector.Detector.load", broken)
    np.save("/tmp/useek_cli_errors_cloud.npy", np.random.default_rng(0).normal(size=(500, 3)))
    code, text = run(["detect", "/tmp/useek_cli_errors_cloud.npy", "--model", "knife"], capsys)
    assert code == 2 and "error: RuntimeError: something inside went wrong (add --debug for the traceback)" in text
    from useek.cli import main

    with pytest.raises(RuntimeError, match="something inside"):
        main(["--debug", "detect", "/tmp/useek_cli_errors_cloud.npy", "--model", "knife"])
    assert keypoints is not None
