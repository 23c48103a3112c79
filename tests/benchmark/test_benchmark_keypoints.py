"""``useek benchmark keypoints``: the report from a results dictionary, the data rule, and one
end-to-end run on a tiny procedural set (one training step per model) that is then reused."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from rich.console import Console

from useek.benchmark.keypoints import (
    PAPER_MIOU,
    ROW_LABELS,
    KeypointBenchmarkSettings,
    ResampledMethod,
    resolve_data,
    run_keypoint_benchmark,
)
from useek.evaluation.report import keypoint_table_markdown, write_keypoint_report

def _metrics(miou: float, das: float = 0.5, seconds: float = 0.01) -> dict:
    factors = [0.05, 0.1, 0.2]
    return {
        "miou": miou,
        "das": das,
        "seconds_per_cloud": seconds,
        "threshold_curve": {"factors_of_longest_span": factors, "miou": [miou / 2, miou, min(1.0, 2 * miou)]},
    }


def _results() -> dict:
    rows = {"iss": _metrics(0.30), "skeleton_merger": _metrics(0.10), "useek": _metrics(0.62), "teacher_canonical": _metrics(0.65)}
    return {
        "command": "useek benchmark keypoints --test",
        "settings": {"seed": 0},
        "code_version": "abc123",
        "paper_miou": PAPER_MIOU,
        "row_labels": ROW_LABELS,
        "categories": {
            "knife": {"data": "procedural", "n_test": 5, "rows": rows, "stage_seconds": {"student": 12.0}},
            "bathtub": {"data": "real", "n_test": 4, "rows": {"useek": _metrics(0.2), "skeleton_merger": _metrics(0.05)}},
        },
        "timings_seconds": {"knife": {"total": 30.0}, "total": 31.0},
    }


def test_table_has_paper_columns_margins_and_times():
    text = keypoint_table_markdown(_results())
    assert "knife (procedural, n=5)" in text and "knife: paper" in text
    assert "bathtub (real, n=4)" in text and "bathtub: paper" not in text  # no paper numbers for bathtub
    assert "| USEEK | 62.0 / 50.0 | 60.3 |" in text
    # margin over the best baseline (ISS 30.0), gap to the canonical teacher, ratio to Skeleton Merger
    assert "| knife | 62.0 | ISS 30.0 | +32.0 | 65.0 | -3.0 | 6.2x |" in text
    assert "| bathtub | 20.0 | Skeleton Merger 5.0 | +15.0 | - | - | 4.0x |" in text
    assert "useek benchmark keypoints --test" in text


def test_report_files(tmp_path):
    panel = (np.random.default_rng(0).normal(size=(64, 3)), np.zeros((3, 3)), np.ones((3, 3)))
    written = write_keypoint_report(_results(), tmp_path, {"knife": [panel, panel], "bathtub": [panel, panel, panel]})
    assert {p.name for p in written} == {"results.json", "table.md", "curves.png", "qualitative.png"}
    assert json.loads((tmp_path / "results.json").read_text())["categories"]["knife"]["n_test"] == 5
    assert all(p.stat().st_size > 1000 for p in written if p.suffix == ".png")


def test_settings_refuse_unknown_rows_and_categories(tmp_path):
    with pytest.raises(ValueError, match="unknown rows"):
        KeypointBenchmarkSettings(data=tmp_path, categories=["knife"], out=tmp_path, rows=["useek", "magic"])
    with pytest.raises(ValueError, match="unknown category"):
        KeypointBenchmarkSettings(data=tmp_path, categories=["teapot"], out=tmp_path)


class _First:
    name = "first"

    def detect(self, points):
        return np.asarray(points)[:2]


def test_resampled_method_reduces_the_input():
    P = np.random.default_rng(1).normal(size=(300, 3))
    m = ResampledMethod(_First(), 100)
    assert m.name == "first@100"
    out = m.detect(P)
    assert out.shape == (2, 3) and all(np.isclose(P, row).all(axis=1).any() for row in out)
    np.testing.assert_array_equal(ResampledMethod(_First(), 500).detect(P), P[:2])  # fewer points: unchanged


@pytest.fixture(scope="module")
def tiny_procedural(tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("bench_procedural")
    generate_dataset("airplane", 26, root, seed=11, workers=1, progress=False)
    return root


def test_data_rule_real_where_enough_clouds(keypointnet_root, tiny_procedural):
    assert resolve_data("bathtub", keypointnet_root, tiny_procedural, 26, 11).kind == "real"
    # 13 real airplanes are too few to train on: the procedural set is used
    src = resolve_data("airplane", keypointnet_root, tiny_procedural, 26, 11)
    assert src.kind == "procedural" and src.root == tiny_procedural


@pytest.mark.slow
def test_benchmark_end_to_end_then_reuses_everything(tiny_procedural, tmp_path):
    settings = KeypointBenchmarkSettings(
        data=tmp_path / "no_real_data",
        categories=["airplane"],
        out=tmp_path / "report",
        runs=tmp_path / "runs",
        procedural=tiny_procedural,
        teacher_epochs=1,
        student_epochs=1,
        max_steps=1,
        test_limit=3,
        training_ablations=["airplane"],
        training_ablation_variants=["baseline", "threshold 0.05"],
        training_ablation_epochs=1,
        progress=False,
    )
    first = run_keypoint_benchmark(settings, Console(quiet=True))
    entry = first["categories"]["airplane"]
    assert entry["data"] == "procedural" and entry["n_test"] == 3
    assert list(entry["rows"]) == list(ROW_LABELS)
    for row, m in entry["rows"].items():
        assert 0.0 <= m["miou"] <= 1.0 and m["seconds_per_cloud"] > 0, row
        assert m["transformed"] == (row != "teacher_canonical")
    assert set(entry["ablations"]["points"]) == {"512", "1024", "2048"}
    variants = entry["training_ablations"]["variants"]
    assert set(variants) == {"baseline", "threshold 0.05"} and variants["threshold 0.05"]["threshold"] == 0.05
    ablation_runs = settings.runs / "airplane" / "ablations"
    assert (ablation_runs / "labels_t0.05_e1.2").is_dir()
    assert not (ablation_runs / "labels_t0.1_e1.2").exists()  # the baseline reuses the pipeline's labels
    assert "negatives per positive" in (settings.out / "table.md").read_text()
    for name in ("table.md", "results.json", "curves.png", "qualitative.png"):
        assert (settings.out / name).is_file()
    for run in ("teacher", "labels", "student", "teacher_so3", "teacher_sprin", "student_kl"):
        assert (settings.runs / "airplane" / run).is_dir()
    selection = entry["teacher_selection"]  # the seeds the pipeline trained, and the one it kept
    assert selection["chosen"] in {c["run"] for c in selection["candidates"]}
    seeds_time = entry["stage_seconds"][f"teacher, all {len(selection['candidates'])} seeds (recorded training)"]
    assert seeds_time >= entry["stage_seconds"]["teacher (recorded training)"] > 0

    console = Console(record=True, width=200)
    second = run_keypoint_benchmark(settings, console)
    log = console.export_text()
    # every run is reused: the 7 of the report, and the extra teacher seeds that one-epoch
    # teachers earn by collapsing (the pipeline's --teacher-seeds rule)
    extra_seeds = len(re.findall(r"teacher \(seed \d+\): finished earlier", log))
    assert extra_seeds == len(set(re.findall(r"teacher \(seed (\d+)\)", log)))  # no extra seed retrained
    assert log.count("finished earlier") == 7 + extra_seeds and log.count("labels: made earlier") == 3
    again = second["categories"]["airplane"]["rows"]
    # deterministic: the same models give the same numbers, the ICP row included (its RANSAC is
    # seeded numpy, useek.baselines.registration)
    assert "skeleton_merger_icp" in entry["rows"]
    for row, m in entry["rows"].items():
        assert again[row]["miou"] == m["miou"] and again[row]["das"] == m["das"], row


# ----------------------------------------------------------------------------------------------
# the row table


def test_committed_reports_render_to_their_committed_tables():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "docs" / "results" / "keypoints"
    # the keypoint benchmark's reports (other reports beside them, e.g. real_shapes/, have their own tables)
    reports = sorted(p for p in root.rglob("results.json") if "row_labels" in json.loads(p.read_text()))
    assert reports, "no committed keypoint report"
    for path in reports:
        rendered = keypoint_table_markdown(json.loads(path.read_text()))
        assert rendered == (path.parent / "table.md").read_text(), path


def test_row_table_is_the_one_source_of_rows():
    from useek.benchmark.rows import KEYPOINT_ROWS, ROWS
    from useek.evaluation.registry import available_methods

    keys = [row.key for row in KEYPOINT_ROWS]
    assert list(ROW_LABELS) == keys == list(PAPER_MIOU) == list(ROWS)
    assert ROW_LABELS["useek"] == "USEEK" and PAPER_MIOU["useek"] == {"airplane": 85.5, "chair": 53.8, "guitar": 70.2, "knife": 60.3}
    assert PAPER_MIOU["iss"]["chair"] == 9.9 and PAPER_MIOU["teacher_canonical"]["knife"] == 40.3
    assert all(row.method in available_methods() for row in KEYPOINT_ROWS)
    extras = [row.train.folder for row in KEYPOINT_ROWS if row.train]
    assert extras == ["teacher_so3", "teacher_sprin", "student_kl"]
    assert [r.key for r in KEYPOINT_ROWS if not r.baseline] == ["useek", "teacher_canonical"]
    assert [r.key for r in KEYPOINT_ROWS if not r.transformed] == ["teacher_canonical"]
    with pytest.raises(ValueError, match="extra run"):
        type(KEYPOINT_ROWS[0])("x", "X", {}, "teacher", "teacher", KEYPOINT_ROWS[2].train)


def test_row_methods_build_each_row_as_before(monkeypatch, tmp_path):
    from pathlib import Path

    import useek.benchmark.keypoints as bench

    built = []
    monkeypatch.setattr(bench, "build_method", lambda name, category, **options: built.append((name, category, options)) or name)
    p = {n: tmp_path / n for n in ("teacher", "student", "teacher_so3", "teacher_sprin", "student_kl")}
    models = bench.CategoryModels(
        p["teacher"], p["student"], [0, 2], extra={n: p[n] for n in ("teacher_so3", "teacher_sprin", "student_kl")},
        extra_channels={"teacher_so3": [1, 3], "teacher_sprin": None},
    )
    source = bench.DataSource(Path("data"), "procedural")
    specs = bench.row_methods("knife", models, source, list(ROW_LABELS))
    assert [(key, transformed) for key, _, transformed in specs] == [(k, k != "teacher_canonical") for k in ROW_LABELS]
    for _, factory, _ in specs:
        factory()
    t, s = str(p["teacher"]), str(p["student"])
    assert built == [
        ("iss", "knife", {"k": 2}),
        ("teacher", "knife", {"model": t, "channels": [0, 2]}),
        ("teacher", "knife", {"model": str(p["teacher_so3"]), "channels": [1, 3]}),
        ("teacher_icp", "knife", {"model": t, "channels": [0, 2], "data": "data"}),
        ("teacher", "knife", {"model": str(p["teacher_sprin"]), "channels": None}),
        ("useek", "knife", {"model": str(p["student_kl"])}),
        ("useek", "knife", {"model": s}),
        ("teacher", "knife", {"model": t, "channels": [0, 2]}),
    ]
    only = bench.row_methods("knife", models, source, ["useek", "iss"])
    assert [key for key, _, _ in only] == ["useek", "iss"]
    with pytest.raises(KeyError, match="no 'teacher_so3' run"):
        bench.row_methods("knife", bench.CategoryModels(p["teacher"], p["student"], [0]), source, ["skeleton_merger_aug"])[0][1]()


def test_benchmark_settings_come_from_the_pipeline(tmp_path):
    from useek.benchmark.keypoints import TRAINING_ABLATIONS, pipeline_settings, DataSource
    from useek.pipeline import PipelineSettings

    s = KeypointBenchmarkSettings(data=tmp_path, categories=["knife"], out=tmp_path, runs=tmp_path / "runs", max_steps=3, student_epochs=4)
    pipe = pipeline_settings(s, "knife", DataSource(tmp_path / "d", "real"))
    assert pipe.out == tmp_path / "runs" / "knife" and pipe.data == tmp_path / "d" and pipe.student_epochs == 4
    student, teacher = pipe.fit_config("student", 6), pipe.fit_config("teacher")
    defaults = PipelineSettings(tmp_path, "knife", tmp_path)
    assert (student.epochs, student.batch_size, student.lr, student.max_steps_per_epoch) == (6, defaults.student_batch, defaults.student_lr, 3)
    assert (teacher.epochs, teacher.batch_size, teacher.lr) == (s.teacher_epochs, defaults.teacher_batch, defaults.teacher_lr)
    assert (student.batch_size, student.lr, defaults.student_points) == (8, 1e-3, 2048)  # the values once written here
    assert TRAINING_ABLATIONS["baseline"] == (defaults.negatives, defaults.threshold, defaults.expansion)
    with pytest.raises(ValueError, match="stage"):
        pipe.fit_config("labels")
