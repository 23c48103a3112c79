"""A property-based fuzz of the file readers and the command line: malformed JSON and YAML, wrong
types, NaN and inf, empty and huge arrays, wrong shapes. Every reader either reads the input or
raises a ValueError (FileNotFoundError for a missing file) that names the problem; every command
exits 0, or 2 with one line, never with a traceback. About 1,300 cases per run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
NUMBERS = st.one_of(st.integers(-10**12, 10**12), st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0, -1, 1e308, -0.0, 1e-320]))
SCALARS = st.one_of(st.none(), st.booleans(), NUMBERS, st.text(max_size=8))
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=6), inner, max_size=5)), max_leaves=20)
REFUSED = (ValueError, FileNotFoundError)


def _vector(length: int):
    return st.one_of(st.lists(NUMBERS, min_size=length, max_size=length), st.lists(NUMBERS, max_size=length + 2), VALUES)


def _matrix():
    good = np.eye(4).tolist()
    return st.one_of(st.just(good), st.lists(st.lists(NUMBERS, min_size=4, max_size=4), min_size=4, max_size=4), st.lists(_vector(4), max_size=5), VALUES)


def _write(path: Path, value) -> Path:
    path.write_text(value if isinstance(value, str) else json.dumps(value, allow_nan=True))
    return path


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@FAST
@given(demo=st.one_of(VALUES, st.fixed_dictionaries(
    {"gripper_pose": _matrix(), "keypoints": st.one_of(VALUES, st.dictionaries(st.one_of(st.text(max_size=3), st.integers(-3, 30).map(str)), _vector(3), max_size=4))},
    optional={"cloud": st.one_of(st.just("missing.ply"), VALUES), "frames": st.one_of(st.just("nowhere"), VALUES), "near": _vector(3)},
)))
def test_demo_files_read_or_name_the_problem(folder, demo):
    from useek.perception.grasp import load_demo

    path = _write(folder / "demo.json", demo)
    try:
        loaded = load_demo(path)
    except REFUSED as exc:
        assert str(exc)
        return
    assert np.isfinite(loaded.cloud).all() and loaded.gripper_pose.shape == (4, 4)


@FAST
@given(camera=st.one_of(VALUES, st.fixed_dictionaries(
    {"intrinsics": st.one_of(VALUES, st.fixed_dictionaries({k: st.one_of(NUMBERS, SCALARS) for k in ("fx", "fy", "cx", "cy", "width", "height")})),
     "world_T_camera": _matrix(), "depth": st.one_of(st.just("depth.png"), VALUES), "depth_scale": st.one_of(NUMBERS, SCALARS)},
    optional={"rgb": VALUES, "mask": VALUES},
)))
def test_camera_files_read_or_name_the_problem(folder, camera):
    from useek.perception.frames import read_frames

    scene = folder / "scene"
    scene.mkdir(exist_ok=True)
    _write(scene / "cam.json", camera)
    try:
        read_frames(scene)
    except REFUSED as exc:
        assert str(exc)


def _declaration():
    fields = {
        "name": st.one_of(st.just("thing"), VALUES), "category": st.one_of(st.just("mug"), VALUES), "folder": st.one_of(st.just("x"), VALUES),
        "up": st.one_of(st.sampled_from(["+y", "-z", "+q", "y"]), VALUES), "front": st.one_of(st.sampled_from(["+z", "+y"]), VALUES),
    }
    optional = {
        "scale": st.one_of(NUMBERS, SCALARS), "mass": st.one_of(NUMBERS, SCALARS), "collision": st.one_of(st.just("vhacd"), st.lists(st.text(max_size=4), max_size=3), VALUES),
        "keypoints": st.one_of(st.just("rule:mug"), st.just("rule:teapot"), st.dictionaries(st.integers(0, 12), _vector(3), max_size=3), VALUES),
        "symmetry": st.one_of(st.sampled_from(["x", "y", "w"]), VALUES),
    }
    return st.fixed_dictionaries(fields, optional=optional)


@FAST
@given(data=st.one_of(VALUES, st.fixed_dictionaries({"objects": st.one_of(st.lists(_declaration(), max_size=3), VALUES)})))
def test_object_declarations_read_or_name_the_problem(folder, data):
    from useek.sim.scanned import load_declarations

    path = folder / "objects.yaml"
    path.write_text(yaml.safe_dump(data, allow_unicode=True))
    try:
        load_declarations(path)
    except REFUSED as exc:
        assert str(exc)


@FAST
@given(data=st.one_of(VALUES, st.dictionaries(st.sampled_from(["airplane", "teapot"]), st.one_of(VALUES, st.fixed_dictionaries(
    {"grasps": st.one_of(VALUES, st.lists(st.fixed_dictionaries({"name": VALUES, "start": VALUES, "end": VALUES, "fraction": st.one_of(NUMBERS, SCALARS)},
                                                              optional={"approach": _vector(3), "offset": _vector(3)}), max_size=2))},
    optional={"initial": VALUES, "target_low": _vector(3), "lift": st.one_of(NUMBERS, SCALARS), "demo_rotation": st.one_of(st.sampled_from(["lying", "flat"]), _matrix()),
              "centre_grasps": VALUES},
)), max_size=2)))
def test_task_files_read_or_name_the_problem(folder, data):
    from useek.sim.tasks import load_tasks

    path = folder / "tasks.yaml"
    path.write_text(yaml.safe_dump(data, allow_unicode=True))
    try:
        load_tasks(path)
    except REFUSED as exc:
        assert str(exc)


@FAST
@given(data=st.dictionaries(st.sampled_from(["knife", "teapot"]), st.one_of(VALUES, st.fixed_dictionaries(
    {"primary": st.one_of(VALUES, st.fixed_dictionaries({"axis": st.sampled_from(["x", "y", "q"]), "kind": st.sampled_from(["keypoints", "flat_side", "x"]),
                                                            "from": VALUES, "to": VALUES})),
     "secondary": VALUES, "origin": st.one_of(VALUES, st.fixed_dictionaries({"kind": st.sampled_from(["keypoint", "mean", "grasp_on_axis", "z"]), "ids": VALUES}))},
    optional={"tolerance": st.one_of(NUMBERS, SCALARS), "roll_candidates": VALUES, "half_turn_check": VALUES},
)), max_size=2))
def test_frame_rules_read_or_name_the_problem(data):
    from useek.manipulation.frames import parse_frame_rules

    try:
        parse_frame_rules(data)
    except REFUSED as exc:
        assert str(exc)


@FAST
@given(data=st.one_of(VALUES, st.fixed_dictionaries({"joints": st.one_of(VALUES, st.lists(NUMBERS, min_size=8, max_size=8), st.dictionaries(st.sampled_from(
    ["panda_joint1", "panda_joint7", "panda_finger_joint1", "elbow"]), st.one_of(NUMBERS, SCALARS), max_size=4))}, optional={"base": _matrix()})))
def test_joint_states_read_or_name_the_problem(data):
    from useek.robot.panda import panda_model
    from useek.robot.state import joint_state_from

    try:
        joint_state_from(data, panda_model())
    except REFUSED as exc:
        assert str(exc)


@FAST
@given(kind=st.sampled_from([".npy", ".ply", ".xyz", ".txt", ".pcd"]), payload=st.one_of(
    st.binary(max_size=200),
    st.builds(lambda n, d: np.full((n, d), np.nan), st.integers(0, 50), st.integers(1, 5)),
    st.builds(lambda n, v: np.full((n, 3), v, dtype=np.float64), st.integers(0, 300), NUMBERS),
))
def test_cloud_files_read_or_name_the_problem(folder, kind, payload):
    from useek.data.cloud_io import read_cloud

    path = folder / f"cloud{kind}"
    if isinstance(payload, bytes):
        path.write_bytes(payload)
    elif kind == ".npy":
        np.save(path, payload)
    else:
        path.write_text("\n".join(" ".join(str(v) for v in row) for row in np.asarray(payload)))
    try:
        points = read_cloud(path)
    except REFUSED as exc:
        assert str(exc)
        return
    assert points.ndim == 2 and points.shape[1] == 3


def _objects(folder: Path, cloud: Path) -> Path:
    """A folder holding the fuzzed file as its one object (fewer than the splits need)."""
    objects = folder / "objects"
    objects.mkdir(exist_ok=True)
    for old in objects.iterdir():
        old.unlink()
    (objects / cloud.name).write_bytes(cloud.read_bytes())
    return objects


CLI_CASES = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@CLI_CASES
@given(content=st.one_of(VALUES, st.binary(max_size=64)), command=st.sampled_from(["detect", "place", "grasp", "pipeline-objects", "sim-record", "sim-evaluate"]),
       kind=st.sampled_from([".npy", ".ply", ".xyz"]))
def test_commands_exit_2_with_one_line_on_bad_files(folder, capsys, content, command, kind):
    """Bad input files and values through the real command line: exit code 2 and one line (each
    command has one input that is wrong whatever the fuzzed file holds: no data root, an unknown
    method, a folder with no frames, so that none of them runs for long)."""
    from useek.cli import main

    bad = folder / "bad.json"
    cloud = folder / f"bad{kind}"
    for path in (bad, cloud):
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            _write(path, content)
    argv = {
        "detect": ["detect", str(cloud), "--model", "knife"],
        "place": ["place", str(folder), "--joints", str(bad), "--model", "knife", "--rule", "knife", "--demo", str(bad), "--target", str(bad)],
        "grasp": ["grasp", str(folder / "no_frames"), "--model", "knife", "--rule", "knife", "--demo", str(bad)],
        "pipeline-objects": ["pipeline", "--objects", str(_objects(folder, cloud)), "--name", "fuzzed", "--out", str(folder / "run")],
        "sim-record": ["sim", "record", str(bad), "--category", "knife", "--data", str(folder / "nodata")],
        "sim-evaluate": ["sim", "evaluate", "--category", "knife", "--method", "no-such-method", "--out", str(folder / "eval"), "--tasks", str(bad), "--episodes", "1"],
    }[command]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    captured = capsys.readouterr()
    assert exit_info.value.code == 2, (argv, captured.out, captured.err)
    assert "Traceback" not in captured.out + captured.err
    assert "error:" in captured.out + captured.err
