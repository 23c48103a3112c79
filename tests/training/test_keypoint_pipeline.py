"""Teacher -> labels -> student -> Detector on a tiny procedural data set (tiny configs).

Covers: the teacher lowers its loss, resume gives identical next-step losses, label masks and
their refusal rules, the student trains, the Detector is exactly SE(3)-equivariant (100 random
transforms on procedural and real clouds), bad input and mismatched models are refused, and
the CLI's detect writes the documented JSON.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from useek.cli import app
from useek.data.keypointnet import load_category
from useek.detector import Detector, resolve_model
from useek.geometry import apply_transform, random_transform
from useek.training.checkpoints import CheckpointError, load_state
from useek.training.labels import LabelSet, keypoint_masks, make_labels
from useek.training.loop import FitConfig, fit
from useek.training.student import StudentSettings, StudentTask
from useek.training.teacher import TeacherSettings, TeacherTask

from tiny_configs import N_POINTS, tiny_teacher_settings

@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("procedural")
    generate_dataset("airplane", 30, root, seed=5, n_points=N_POINTS, workers=1, progress=False)
    return root


@pytest.fixture(scope="module")
def trained(tiny_data, tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    cfg = FitConfig(epochs=3, batch_size=7, lr=3e-3, seed=0, progress=False)
    teacher = fit(TeacherTask(tiny_data, tiny_teacher_settings()), runs / "teacher", cfg)
    labels = make_labels(runs / "teacher", tiny_data, channels=[0, 1, 3], n_points=N_POINTS, progress=False)
    labels.save(runs / "labels")
    student = fit(
        StudentTask(runs / "labels", StudentSettings(size="tiny")),
        runs / "student",
        dataclasses.replace(cfg, epochs=2),
    )
    return {"root": tiny_data, "runs": runs, "teacher": teacher, "student": student, "labels": labels}


def test_teacher_lowers_loss(trained):
    hist = trained["teacher"].history
    assert hist[-1]["train_loss"] < hist[0]["train_loss"]
    assert all(np.isfinite(r["val_loss"]) for r in hist)


def test_teacher_resume_gives_identical_next_step(tiny_data, tmp_path):
    cfg = FitConfig(epochs=2, batch_size=7, lr=3e-3, seed=1, progress=False, max_steps_per_epoch=2)
    full = fit(TeacherTask(tiny_data, tiny_teacher_settings()), tmp_path / "full", cfg)
    fit(TeacherTask(tiny_data, tiny_teacher_settings()), tmp_path / "part", dataclasses.replace(cfg, epochs=1))
    resumed = fit(TeacherTask(tiny_data, tiny_teacher_settings()), tmp_path / "part", cfg, resume=True)
    assert resumed.history[1]["train_loss"] == pytest.approx(full.history[1]["train_loss"], rel=1e-5)
    a, b = load_state(tmp_path / "full" / "last.ckpt")["model"], load_state(tmp_path / "part" / "last.ckpt")["model"]
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)


def test_teacher_refuses_mismatched_resume(tiny_data, trained):
    other = tiny_teacher_settings(k=5)
    with pytest.raises(CheckpointError, match="differs"):
        fit(TeacherTask(tiny_data, other), trained["runs"] / "teacher", FitConfig(epochs=4, batch_size=7, progress=False), resume=True)


def test_teacher_keypoints_are_convex_combinations(trained):
    from useek.baselines.skeleton_merger import TeacherDetector

    det = TeacherDetector(trained["runs"] / "teacher")
    shape = load_category(trained["root"], "airplane", "test", semantic_ids=None).shapes[0]
    kp, w, idx = det.predict(shape.points)
    assert np.all(w >= 0) and np.allclose(w.sum(1), 1.0, atol=1e-5)
    assert np.allclose(kp, w @ shape.points[idx], atol=1e-5)


def test_bad_teacher_settings():
    with pytest.raises(ValueError, match="at least 2"):
        TeacherSettings("airplane", 1)
    with pytest.raises(ValueError, match="unknown category"):
        TeacherSettings("spaceship", 4)
    with pytest.raises(ValueError, match="augment"):
        TeacherSettings("airplane", 4, augment="flip")


def test_label_masks_rule():
    pts = np.array([[0, 0, 0], [0.05, 0, 0], [0.5, 0, 0], [1, 0, 0]], dtype=float)
    masks = keypoint_masks(pts, np.array([[0.0, 0, 0]]), expansion=1.0, threshold=0.1)
    assert masks[:, 0].tolist() == [True, True, False, False]
    with pytest.raises(ValueError, match="threshold"):
        keypoint_masks(pts, pts[:1], threshold=1.5)


def test_label_masks_default_expansion_is_1_2_about_the_centroid():
    # 151 points on a line, x = -1.5, -1.48, ..., 1.5 (spacing 0.02), shifted off the origin so
    # that the expansion must be about the centroid c; one teacher keypoint at c + (1, 0, 0)
    c = np.array([0.3, -0.2, 0.5])
    x = np.linspace(-1.5, 1.5, 151)
    pts = c + np.outer(x, [1.0, 0.0, 0.0])
    masks = keypoint_masks(pts, c[None] + [1.0, 0.0, 0.0])  # defaults: expansion 1.2, threshold 0.1
    # expanded keypoint at x = 1.2; distances |x - 1.2| span 0 .. 2.7, so the positives are
    # |x - 1.2| < 0.27: x = 0.94 .. 1.46, points 122 .. 148. Without the expansion (x = 1.0,
    # distances 0 .. 2.5) they would be x = 0.76 .. 1.24; with 1.3, x = 1.04 .. 1.5
    assert masks.shape == (151, 1)
    assert np.flatnonzero(masks[:, 0]).tolist() == list(range(122, 149))
    assert np.array_equal(masks, keypoint_masks(pts, c[None] + [1.0, 0.0, 0.0], expansion=1.2, threshold=0.1))
    assert np.flatnonzero(keypoint_masks(pts, c[None] + [1.0, 0.0, 0.0], expansion=1.0))[[0, -1]].tolist() == [113, 137]


def test_label_set_contents_and_round_trip(trained):
    labels = LabelSet.load(trained["runs"] / "labels")
    made = trained["labels"]
    # the loaded set is the saved one, array by array
    assert labels.settings == made.settings
    for name in ("split", "model_ids", "points", "masks", "teacher_keypoints", "teacher_weights"):
        saved, loaded = getattr(made, name), getattr(labels, name)
        assert loaded.dtype == saved.dtype and np.array_equal(loaded, saved), name
    # made at the default expansion, 1.2, which changes the masks against no expansion
    assert labels.settings.expansion == 1.2 and labels.settings.threshold == 0.1
    for i in range(len(labels.masks)):
        expected = keypoint_masks(labels.points[i], labels.teacher_keypoints[i], 1.2, 0.1)
        assert np.array_equal(labels.masks[i], expected), i
    unexpanded = np.stack([keypoint_masks(p, k, 1.0, 0.1) for p, k in zip(labels.points, labels.teacher_keypoints)])
    assert not np.array_equal(unexpanded, labels.masks)
    assert labels.masks.shape[1:] == (N_POINTS, 3)
    assert labels.settings.channels == [0, 1, 3]
    assert all(labels.masks[i].any(axis=0).all() for i in range(len(labels.masks)))  # no empty channel
    assert set(labels.split.tolist()) == {"train", "val"}
    assert np.allclose(labels.teacher_weights.sum(-1), 1.0, atol=1e-4)
    with pytest.raises(ValueError, match="channels"):
        make_labels(trained["runs"] / "teacher", trained["root"], channels=[0, 9], progress=False)


def test_student_trains_and_refuses_other_labels(trained, tmp_path):
    hist = trained["student"].history
    assert hist[-1]["train_loss"] < hist[0]["train_loss"]
    other = make_labels(trained["runs"] / "teacher", trained["root"], channels=[0, 1], n_points=N_POINTS, progress=False)
    other.save(tmp_path / "other_labels")
    with pytest.raises(CheckpointError, match="differs"):
        fit(StudentTask(tmp_path / "other_labels", StudentSettings(size="tiny")), trained["runs"] / "student",
            FitConfig(epochs=3, batch_size=7, progress=False), resume=True)


def test_partial_views_are_labelled_and_mixed_into_student_training(trained, tmp_path):
    from useek.training.views import ViewSet, make_views, ring_directions, view_masks

    d = ring_directions(np.random.default_rng(0))
    assert d.shape == (4, 3) and np.allclose(np.linalg.norm(d, axis=1), 1.0)
    labels_dir = trained["runs"] / "labels"
    views = make_views(labels_dir, trained["root"], views=2, kinds=("ring", "single"), seed=3, progress=False)
    labels = trained["labels"]
    S, N, K = labels.masks.shape
    assert views.points.shape == (S, 2, N, 3) and views.masks.shape == (S, 2, N, K)
    assert views.masks.any(axis=2).all()  # every channel of every view has a positive
    # a view's points lie on the shape: each is near a complete-cloud point
    gap = np.linalg.norm(views.points[0, 0][:, None] - labels.points[0][None], axis=-1).min(axis=1)
    assert np.median(gap) < 0.05
    # the complete cloud seen as a "view" gets exactly its own labels
    assert np.array_equal(view_masks(labels.points[0], labels.points[0], labels.teacher_keypoints[0], labels.settings.expansion, labels.settings.threshold), labels.masks[0])
    views.save(tmp_path / "views")
    loaded = ViewSet.load(tmp_path / "views")
    assert np.array_equal(loaded.masks, views.masks)
    task = StudentTask(labels_dir, StudentSettings(size="tiny", loss="kl"), tmp_path / "views")
    assert task.variants == 3 and task.points["train"].shape[0] == 3 * task.n_train
    g = torch.Generator().manual_seed(0)
    batch = task.batch("train", torch.arange(4), g)
    assert batch["points"].shape == (4, N, 3)
    assert torch.allclose(batch["weights"].sum(dim=2), torch.ones(4, K))  # each target is a distribution
    result = fit(task, tmp_path / "student", FitConfig(epochs=1, batch_size=7, lr=3e-3, seed=0, progress=False))
    assert np.isfinite(result.best_val_loss)
    other = make_labels(trained["runs"] / "teacher", trained["root"], channels=[0, 1], n_points=N_POINTS, progress=False)
    other.save(tmp_path / "other_labels")
    with pytest.raises(CheckpointError, match="do not match"):
        StudentTask(tmp_path / "other_labels", StudentSettings(size="tiny"), tmp_path / "views")
    with pytest.raises(ValueError, match="views must be"):
        make_views(labels_dir, trained["root"], views=0)


def _equivariance_check(detector: Detector, cloud: np.ndarray, transforms: int) -> None:
    base = detector.detect(cloud)
    for seed in range(transforms):
        T = random_transform(seed, translation_range=2.0)
        moved = apply_transform(T, cloud).astype(np.float32)
        kp = detector.detect(moved)
        assert np.array_equal(kp.indices, base.indices), f"transform {seed} changed the indices"
        assert np.allclose(kp.xyz, apply_transform(T, base.xyz), atol=1e-4)


def test_detector_is_exactly_equivariant_on_procedural_clouds(trained):
    det = Detector.load(trained["runs"] / "student")
    shape = load_category(trained["root"], "airplane", "test").shapes[0]
    _equivariance_check(det, shape.points, 100)


def test_detector_is_exactly_equivariant_on_real_clouds(trained, keypointnet_root):
    det = Detector.load(trained["runs"] / "student")
    bathtubs = load_category(keypointnet_root, "bathtub", "test").shapes[:2]
    airplane = load_category(keypointnet_root, "airplane", "test").shapes[:1]
    for shape in bathtubs + airplane:
        _equivariance_check(det, shape.points, 100 if shape is bathtubs[0] else 10)


def test_detector_output_and_batch(trained):
    det = Detector.load(trained["runs"] / "student")
    shapes = load_category(trained["root"], "airplane", "test").shapes[:3]
    single = [det.detect(s.points) for s in shapes]
    batched = det.detect_batch([s.points for s in shapes])
    for a, b, s in zip(single, batched, shapes):
        assert np.array_equal(a.indices, b.indices)
        assert a.xyz.shape == (3, 3) and np.all((a.scores >= 0) & (a.scores <= 1))
        assert np.allclose(s.points[a.indices], a.xyz)
    # a larger cloud is reduced by FPS; a smaller one is used as it is
    big = np.concatenate([shapes[0].points, shapes[1].points + 5.0])
    assert det.detect(big).xyz.shape == (3, 3)
    assert det.detect(shapes[0].points[:100]).indices.max() < 100


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((10, 3)), "at least"),
        (np.zeros((100, 2)), "shape"),
        (np.full((100, 3), np.nan), "NaN"),
        (np.ones((100, 3)), "coincide"),
    ],
)
def test_detector_bad_input(trained, bad, message):
    det = Detector.load(trained["runs"] / "student")
    with pytest.raises(ValueError, match=message):
        det.detect(bad)


def test_detector_refuses_wrong_models(trained):
    with pytest.raises(ValueError, match="unknown model"):
        Detector.load("no-such-model")
    with pytest.raises(CheckpointError, match="not a 'student' run"):
        Detector.load(trained["runs"] / "teacher")
    with pytest.raises(CheckpointError, match="trained on 'airplane'"):
        Detector.load(trained["runs"] / "student", category="chair")
    with pytest.raises(ValueError, match="unknown model"):
        resolve_model("")


def test_cli_detect_writes_json(trained, tmp_path):
    from useek.data.cloud_io import write_cloud

    shape = load_category(trained["root"], "airplane", "test").shapes[0]
    write_cloud(tmp_path / "cloud.ply", shape.points)
    result = CliRunner().invoke(
        app,
        ["detect", str(tmp_path / "cloud.ply"), "--model", str(trained["runs"] / "student"), "--out",
         str(tmp_path / "kp.json"), "--png", str(tmp_path / "kp.png"), "--html", str(tmp_path / "kp.html")],
    )
    assert result.exit_code == 0, result.output
    payload = json.loads((tmp_path / "kp.json").read_text())
    assert set(payload) >= {"keypoints", "indices", "scores", "model"}
    assert np.allclose(np.asarray(payload["keypoints"]), shape.points[payload["indices"]], atol=1e-6)
    assert (tmp_path / "kp.png").stat().st_size > 1000 and (tmp_path / "kp.html").stat().st_size > 1000


def test_cli_evaluate_teacher_canonical_and_se3(trained, tmp_path):
    runner = CliRunner()
    for extra, name in (([], "se3"), (["--no-transform"], "canonical")):
        result = runner.invoke(
            app,
            ["evaluate", "--method", "teacher", "--model", str(trained["runs"] / "teacher"), "--data", str(trained["root"]),
             "--category", "airplane", "--out", str(tmp_path / name), *extra],
        )
        assert result.exit_code == 0, result.output
        metrics = json.loads((tmp_path / name / "metrics.json").read_text())
        assert metrics["n_shapes"] > 0 and 0.0 <= metrics["miou"] <= 1.0
        with np.load(tmp_path / name / "predictions.npz") as z:
            assert z["pred"].shape[1:] == (4, 3) and z["gt"].shape[0] == metrics["n_shapes"]


def test_teacher_logs_validation_keypoint_metrics_every_epoch(trained):
    from useek.training.curves import curve_summary, plot_training_curves, read_log

    hist = trained["teacher"].history
    for row in hist:
        assert 0.0 <= row["val_miou"] <= row["val_miou_kept"] + 1e-9 <= 1.0 + 1e-9
        assert row["separation"] >= 0.0
    # the curve report comes from the log alone: no model, no retraining
    log = read_log(trained["runs"] / "teacher")
    assert [r["epoch"] for r in log] == [0.0, 1.0, 2.0]
    assert [r["val_miou_kept"] for r in log] == pytest.approx([r["val_miou_kept"] for r in hist])
    summary = curve_summary(log)
    best = min(range(3), key=lambda i: hist[i]["val_loss"])
    assert summary["best_epoch"] == best + 1 and summary["separation"] == pytest.approx(hist[best]["separation"])
    assert summary["seconds"] == pytest.approx(sum(r["seconds"] for r in hist))
    png = plot_training_curves({"tiny": trained["runs"] / "teacher"}, ["val_miou_kept", "separation", "val_loss"], trained["runs"] / "curves.png")
    assert png.stat().st_size > 1000


def test_labels_are_remade_when_the_data_changes_under_the_same_path(trained, tmp_path):
    """The labels stage reuses labels made from the same teacher and the same clouds: the same
    folder path holding other clouds is other data."""
    import shutil

    from rich.console import Console

    from useek.data.synthetic.dataset import generate_dataset
    from useek.pipeline import labels_stage
    from useek.training.labels import LABELS_META, labels_data_fingerprint

    teacher = trained["runs"] / "teacher"
    data = tmp_path / "data"
    generate_dataset("airplane", 30, data, seed=5, n_points=N_POINTS, workers=1, progress=False)
    quiet = Console(quiet=True)
    labels = labels_stage(teacher, data, tmp_path / "labels", None, 1.2, 0.1, N_POINTS, quiet, progress=False)
    first = json.loads((labels / LABELS_META).read_text())["settings"]["data_fingerprint"]
    stamp = (labels / LABELS_META).stat().st_mtime_ns
    labels_stage(teacher, data, labels, None, 1.2, 0.1, N_POINTS, quiet, progress=False)
    assert (labels / LABELS_META).stat().st_mtime_ns == stamp  # the same data: reused
    shutil.rmtree(data)
    generate_dataset("airplane", 30, data, seed=6, n_points=N_POINTS, workers=1, progress=False)  # other airplanes, same folder
    assert labels_data_fingerprint(data, "airplane", N_POINTS) != first
    labels_stage(teacher, data, labels, None, 1.2, 0.1, N_POINTS, quiet, progress=False)
    assert json.loads((labels / LABELS_META).read_text())["settings"]["data_fingerprint"] == labels_data_fingerprint(data, "airplane", N_POINTS)
