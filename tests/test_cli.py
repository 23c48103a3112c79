"""The command line: help texts, generate -> evaluate (ISS), the demo, and clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from useek.cli import app

runner = CliRunner()
COMMANDS = ["generate", "evaluate", "methods", "demo", "train-teacher", "label", "train-student", "detect", "models", "pipeline"]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help(command):
    result = runner.invoke(app, [command, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage" in result.output and len(result.output) > 200


def test_generate_then_evaluate_iss(tmp_path):
    result = runner.invoke(app, ["generate", "--category", "knife", "--count", "10", "--out", str(tmp_path / "d"),
                                 "--workers", "1", "--points", "512"])
    assert result.exit_code == 0, result.output
    one_line = " ".join(result.output.split())
    assert "10 knife shapes" in one_line and "train 7, val 1, test 2" in one_line
    assert "knife-" not in result.output  # model ids live in the split files, not on the console
    result = runner.invoke(app, ["evaluate", "--method", "iss", "--data", str(tmp_path / "d"), "--category", "knife",
                                 "--split", "all", "--out", str(tmp_path / "e")])
    assert result.exit_code == 0, result.output
    metrics = json.loads((tmp_path / "e" / "metrics.json").read_text())
    assert {"method", "category", "n_shapes", "miou", "das", "threshold_curve"} <= set(metrics)
    assert metrics["n_shapes"] == 10 and 0 <= metrics["miou"] <= 1
    with np.load(tmp_path / "e" / "predictions.npz") as z:
        assert z["pred"].shape == (10, 3, 3) and z["gt"].shape == (10, 3, 3)
        assert z["thresholds"].shape == (10,) and z["model_ids"].shape == (10,)


def test_demo_writes_pictures(tmp_path):
    result = runner.invoke(app, ["demo", "--out", str(tmp_path), "--categories", "guitar", "--count", "3", "--method", "iss", "--sim-episodes", "0"])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert "pick_and_place" not in summary
    assert summary["keypoints"][0]["category"] == "guitar" and summary["keypoints"][0]["n_shapes"] == 3
    assert (tmp_path / "guitar_iss.png").stat().st_size > 10_000


@pytest.mark.slow
def test_demo_auto_uses_the_shipped_student(tmp_path):
    result = runner.invoke(app, ["demo", "--out", str(tmp_path), "--categories", "airplane", "--count", "2", "--sim-episodes", "1"])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["keypoints"][0]["method"] == "useek"
    assert summary["pick_and_place"]["episodes"] == 1 and "pick and place" in result.output
    from PIL import Image

    with Image.open(tmp_path / "pick_and_place_0.gif") as gif:  # an animation, whatever the episode's outcome
        assert gif.n_frames >= 2 and gif.size == (320, 240)


def test_methods_lists_builtin_methods():
    result = runner.invoke(app, ["methods"])
    assert result.exit_code == 0
    assert {"iss", "teacher", "useek"} <= set(result.output.split())


@pytest.mark.parametrize(
    "args, message",
    [
        (["generate", "--category", "spaceship", "--count", "2", "--out", "/tmp/x"], "unknown category"),
        (["evaluate", "--method", "nope", "--data", "/tmp", "--category", "airplane", "--out", "/tmp/x"], "unknown method"),
        (["evaluate", "--method", "teacher", "--data", "/nonexistent", "--category", "airplane", "--out", "/tmp/x"], "needs --model"),
        (["detect", "/nonexistent.ply", "--model", "airplane"], "/nonexistent.ply: no such file"),
    ],
)
def test_bad_arguments_give_clear_errors(args, message):
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert "error" in result.output.lower()
    assert message in result.output


def _all_command_paths():
    from typer.main import get_command

    def walk(command, path):
        yield path
        for name, sub in sorted(getattr(command, "commands", {}).items()):
            yield from walk(sub, [*path, name])

    return list(walk(get_command(app), []))


def test_every_command_and_subcommand_has_help():
    paths = _all_command_paths()
    assert ["sim", "benchmark"] in paths and ["ndf", "train"] in paths and len(paths) > 15
    for path in paths:
        result = runner.invoke(app, [*path, "--help"])
        assert result.exit_code == 0, (path, result.output)
        assert "Usage" in result.output


def test_shared_options_are_declared_once():
    """--threads, --depth-noise, --dropout, ... come from one Annotated alias each, with the
    default of each command."""
    import inspect
    import typing

    from useek.cli import benchmarks, common, grasp, keypoints, sim

    aliases = ("Threads", "ThreadsPerProcess", "DepthNoise", "Dropout")
    uses: dict[str, list[str]] = {alias: [] for alias in aliases}
    for module in (keypoints, benchmarks, sim, grasp):
        commands = [fn for fn in vars(module).values() if inspect.isfunction(fn) and fn.__module__ == module.__name__]
        for fn in commands:
            hints = typing.get_type_hints(fn, include_extras=True)
            for param in inspect.signature(fn).parameters:
                uses.update({a: [*uses[a], fn.__name__] for a in aliases if hints.get(param) == getattr(common, a)})
    assert len(uses["Threads"]) + len(uses["ThreadsPerProcess"]) == 15  # ndf overfit / evaluate, grasp, place, sim scene-keypoints added
    assert len(uses["DepthNoise"]) == len(uses["Dropout"]) == 4


def test_version_prints_the_installed_version_and_exits_0(capsys):
    from importlib.metadata import version

    from useek.cli import main

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0, result.output
    assert result.output.strip() == f"useek {version('useek')}"
    with pytest.raises(SystemExit) as exit_info:  # the console script's path, through the error boundary
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"useek {version('useek')}"
