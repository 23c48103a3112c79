"""Degradations, clean-up steps, the detector's optional clean-up and the robustness benchmark."""

from __future__ import annotations

import numpy as np
import pytest

from useek.evaluation.degradations import AXES, add_outliers, add_table_plane, cut_slab, fewer_points, gaussian_noise, nonuniform_density
from useek.geometry.cleaning import Cleaning, remove_dominant_plane, statistical_outliers, voxel_downsample


def _cloud(n=1000, seed=0):
    return np.random.default_rng(seed).normal(size=(n, 3)) * [0.3, 0.2, 0.1]


def test_degradations_do_what_they_say():
    P = _cloud()
    rng = lambda: np.random.default_rng(3)  # noqa: E731
    diag = np.linalg.norm(P.max(0) - P.min(0))
    noisy = gaussian_noise(P, 0.01, rng())
    assert noisy.shape == P.shape and np.std(noisy - P) == pytest.approx(0.01 * diag, rel=0.1)
    out = add_outliers(P, 0.1, rng())
    assert out.shape[0] == 1100 and (out.min(0) >= P.min(0) - 1e-12).all() and (out.max(0) <= P.max(0) + 1e-12).all()
    thin = nonuniform_density(P, 4.0, rng())
    assert 100 < thin.shape[0] < 700
    np.testing.assert_array_equal(nonuniform_density(P, 0.0, rng()), P)
    assert fewer_points(P, 256, rng()).shape == (256, 3) and fewer_points(P, 5000, rng()).shape == P.shape
    cut = cut_slab(P, 0.3, rng())
    assert cut.shape[0] < P.shape[0] and np.isin(cut, P).all()
    table = add_table_plane(P, 0.5, rng())
    assert table.shape[0] == 1500 and np.isin(P, table).all()
    from useek.geometry.cleaning import remove_dominant_plane

    extra = table[~np.isin(table, P).all(axis=1)]
    centred = extra - extra.mean(axis=0)
    assert np.linalg.svd(centred, compute_uv=False)[-1] < 1e-9  # the added points are one plane
    assert remove_dominant_plane(table, 0.01 * diag).size <= 1000 + 5  # which the clean-up removes
    for axis, (fn, levels, label) in AXES.items():
        assert len(levels) >= 3 and label, axis
        assert np.isfinite(fn(P, levels[-1], rng())).all()


@pytest.mark.parametrize("axis", list(AXES))
def test_level_zero_is_the_clean_cloud_in_its_order(axis):
    """Every axis's first level is the clean input, point for point and in order, so its row is
    the same on every axis (order matters: the table-removal RANSAC samples by index)."""
    fn, levels, _ = AXES[axis]
    P = _cloud(2048)
    np.testing.assert_array_equal(fn(P, levels[0], np.random.default_rng(3)), P)


def test_statistical_outliers_and_plane_removal():
    P = _cloud(500)
    far = np.array([[5.0, 5.0, 5.0], [-6.0, 4.0, 0.0]])
    kept = statistical_outliers(np.concatenate([P, far]))
    assert 500 not in kept and 501 not in kept and len(kept) > 450
    table = np.column_stack([np.random.default_rng(1).uniform(-1, 1, (800, 2)), np.full(800, -0.5)])
    scene = np.concatenate([P, table])
    off = remove_dominant_plane(scene, 0.01)
    assert (off < 500).mean() > 0.97 and len(off) < 600
    np.testing.assert_array_equal(remove_dominant_plane(P, 0.001), np.arange(500))  # no dominant plane


def test_voxel_downsample_one_input_point_per_voxel():
    P = _cloud(2000)
    idx = voxel_downsample(P, 0.05)
    assert len(idx) == len(np.unique(np.floor(P / 0.05), axis=0)) and (np.diff(idx) > 0).all()
    with pytest.raises(ValueError, match="voxel"):
        voxel_downsample(P, 0.0)


def test_detector_cleaning_keeps_equivariance_and_input_points():
    from useek.data.synthetic import generate_shape, sample_annotated_cloud
    from useek.detector import Detector
    from useek.geometry import apply_transform, random_transform

    cloud = sample_annotated_cloud(generate_shape("knife", 5), seed=5)[0].points.astype(np.float64)
    noisy = add_outliers(cloud, 0.05, np.random.default_rng(0))
    det = Detector.load("knife", cleaning=Cleaning(outliers=True))
    base = det.detect(noisy)
    np.testing.assert_array_equal(noisy[base.indices], base.xyz)
    for seed in range(3):
        T = random_transform(seed)
        moved = det.detect(apply_transform(T, noisy))
        np.testing.assert_array_equal(moved.indices, base.indices)
    with pytest.raises(ValueError, match="survive"):
        Detector.load("knife", cleaning=Cleaning(plane=10.0)).detect(cloud[:40])


@pytest.mark.slow
def test_robustness_benchmark_small_run(tmp_path):
    from useek.benchmark.robustness import RobustnessSettings, run_robustness_benchmark
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path / "data"
    generate_dataset("knife", 10, root, seed=4, workers=1, progress=False)
    s = RobustnessSettings(data=tmp_path / "none", categories=["knife"], out=tmp_path / "report", runs=tmp_path / "runs", procedural=root, test_limit=2, axes=["noise", "views"], progress=False)
    results = run_robustness_benchmark(s)
    axes = results["categories"]["knife"]["axes"]
    assert set(axes) == {"noise", "views"}
    assert set(axes["noise"]) == {"useek", "useek + outlier removal", "useek + voxel grid", "useek + table removal", "iss"}  # no teacher run
    assert set(axes["views"]["useek"]) == {"single view", "4 fused views"}
    assert all(0 <= m["miou"] <= 1 for per in axes["noise"].values() for m in per.values())
    for name in ("table.md", "results.json", "noise.png", "views.png"):
        assert (s.out / name).is_file()
    with pytest.raises(ValueError, match="unknown axes"):
        RobustnessSettings(data=root, categories=["knife"], out=tmp_path, axes=["fog"])


@pytest.mark.slow
def test_robustness_categories_as_parallel_jobs_give_the_same_table(tmp_path):
    """Two categories run as two jobs at once (local processes) give the sequential run's numbers."""
    from useek.benchmark.robustness import RobustnessSettings, run_robustness_benchmark
    from useek.data.synthetic.dataset import generate_dataset
    from useek.executors import LocalExecutor

    root = tmp_path / "data"
    generate_dataset("knife", 10, root, seed=4, workers=1, progress=False)
    generate_dataset("airplane", 10, root, seed=3, workers=1, progress=False)

    def run(label, **extra):
        s = RobustnessSettings(data=tmp_path / "none", categories=["knife", "airplane"], out=tmp_path / label, runs=tmp_path / "runs", procedural=root,
                               test_limit=2, axes=["noise"], progress=False)
        results = run_robustness_benchmark(s, **extra)
        return {c: {m: {lvl: v["miou"] for lvl, v in per.items()} for m, per in e["axes"]["noise"].items()} for c, e in results["categories"].items()}

    sequential = run("sequential")
    parallel = run("parallel", executor=LocalExecutor(2))
    assert list(parallel) == ["knife", "airplane"] and parallel == sequential
