"""useek.io: report writing."""

from __future__ import annotations

from pathlib import Path

import pytest
from repo_scripts import load_repo_script

from useek.io import category_path, labelled_path, print_or_write, unique_pairs


def test_print_or_write_prints_without_a_path_and_writes_with_one(tmp_path, capsys):
    print_or_write("| a |\n", None)
    assert capsys.readouterr().out == "| a |\n"
    out = tmp_path / "report.md"
    print_or_write("| b |\n", out)
    assert out.read_text() == "| b |\n" and capsys.readouterr().out == f"wrote {out}\n"
    assert [p.name for p in tmp_path.iterdir()] == ["report.md"]  # no temporary file left


def test_labelled_path_splits_at_the_last_equals_sign():
    assert labelled_path("W=0.3 relative=../runs/x") == ("W=0.3 relative", Path("../runs/x"))
    assert labelled_path("base=runs/a") == ("base", Path("runs/a"))


def test_category_path_splits_at_the_first_equals_sign():
    assert category_path("knife=data/a=b") == ("knife", Path("data/a=b"))


@pytest.mark.parametrize("spec", ["runs/a", "=runs/a", "base=", "="])
def test_a_pair_without_both_sides_is_refused(spec):
    for parse in (labelled_path, category_path):
        with pytest.raises(ValueError, match="expected .*=PATH"):
            parse(spec)


def test_unique_pairs_keeps_the_order_and_refuses_a_label_given_twice():
    pairs = [("b", Path("1")), ("a", Path("2"))]
    assert list(unique_pairs(pairs, "--runs").items()) == pairs
    with pytest.raises(ValueError, match=r"--runs: 'b' given twice"):
        unique_pairs(pairs + [("b", Path("3"))], "--runs")


def test_a_report_script_names_the_bad_option(capsys, monkeypatch):
    """The benchmarks parse their LABEL=PATH options with these, before any work."""
    module = load_repo_script("benchmarks/ndf_layer_growth.py")
    for runs, message in ((["no-label"], "--runs: invalid labelled_path value: 'no-label'"), (["a=x", "a=y"], "--runs: 'a' given twice")):
        argv = ["ndf_layer_growth.py", "observations"] + [f"--runs={r}" for r in runs]
        monkeypatch.setattr("sys.argv", argv)
        with pytest.raises(SystemExit) as stop:
            module.main()
        assert stop.value.code == 2 and message in capsys.readouterr().err
