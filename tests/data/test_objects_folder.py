"""A folder of the user's own objects (meshes, clouds, or both; no annotations) goes through the
pipeline: read, normalised, split, trained, evaluated label-free; bad folders are refused."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from useek.data.objects_folder import ObjectsFolderError, build_objects_root, object_to_source, pca_alignment, read_object

NAME = "myplane"


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    """Eight generated airplanes as plain .obj files (no annotations)."""
    from useek.data.categories import get_category
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("gen")
    generate_dataset("airplane", 8, root, seed=7, n_points=256, workers=1, progress=False)
    folder = tmp_path_factory.mktemp("meshes")
    for d in sorted((root / "meshes" / get_category("airplane").class_id).iterdir()):
        shutil.copy(d / "mesh.obj", folder / f"{d.name}.obj")
    return folder


@pytest.fixture()
def forget_name():
    from useek.data.categories import CATEGORIES, CLASS_ID_TO_NAME

    yield
    cat = CATEGORIES.pop(NAME, None)
    if cat is not None:
        CLASS_ID_TO_NAME.pop(cat.class_id, None)


def test_meshes_clouds_and_a_mix_become_a_root(meshes, tmp_path, forget_name):
    from useek.data.cloud_io import write_cloud
    from useek.data.keypointnet import load_category

    root = build_objects_root(meshes, NAME, tmp_path / "a", n_points=256, progress=False)
    assert sorted(len(v) for v in root.splits.values()) == [1, 2, 5] and not root.skipped
    train = load_category(tmp_path / "a", NAME, split="train", semantic_ids=None).shapes
    p = train[0].points
    assert p.shape == (256, 3) and np.isclose(np.linalg.norm(p.max(0) - p.min(0)), 1.0, atol=1e-5)  # KeypointNet's normalisation
    meta = json.loads((tmp_path / "a" / "objects.json").read_text())
    assert meta["splits"] == root.splits and meta["objects"][train[0].model_id]["file"].endswith(".obj")
    source = read_object(meshes / meta["objects"][train[0].model_id]["file"], 256)  # the same seeded samples
    back = object_to_source(meta, train[0].model_id, p)
    assert np.abs(back.mean(0) - source.mean(0)).max() < 0.02  # mapped back to the file's metres
    # clouds in three formats, and a mix with the meshes
    clouds = tmp_path / "clouds"
    clouds.mkdir()
    for i, f in enumerate(sorted(meshes.iterdir())[:6]):
        pts = read_object(f, 300)
        write_cloud(clouds / f"c{i}{['.npy', '.xyz', '.ply'][i % 3]}", pts)
    assert len(build_objects_root(clouds, NAME, tmp_path / "b", n_points=256, progress=False).objects) == 6
    mixed = tmp_path / "mixed"
    shutil.copytree(meshes, mixed)
    shutil.copy(sorted(clouds.iterdir())[0], mixed / "extra.npy")
    assert {o["file"].rsplit(".", 1)[1] for o in build_objects_root(mixed, NAME, tmp_path / "c", n_points=256, progress=False).objects.values()} == {"obj", "npy"}


def test_bad_folders_are_refused_naming_the_problem(meshes, tmp_path, forget_name):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ObjectsFolderError, match="no object files"):
        build_objects_root(empty, NAME, tmp_path / "o1", progress=False)
    broken = tmp_path / "broken"
    shutil.copytree(meshes, broken)
    (broken / "zz_broken.npy").write_bytes(b"not a numpy file")
    with pytest.raises(ObjectsFolderError, match=r"zz_broken\.npy: not a readable cloud"):
        build_objects_root(broken, NAME, tmp_path / "o2", n_points=256, progress=False)
    kept = build_objects_root(broken, NAME, tmp_path / "o3", n_points=256, skip_unreadable=True, progress=False)
    assert list(kept.skipped) == ["zz_broken.npy"] and len(kept.objects) == 8  # the rest kept, the bad one listed
    few = tmp_path / "few"
    few.mkdir()
    for f in sorted(meshes.iterdir())[:3]:
        shutil.copy(f, few / f.name)
    with pytest.raises(ObjectsFolderError, match="the splits need at least 4"):
        build_objects_root(few, NAME, tmp_path / "o4", n_points=256, progress=False)
    nan = tmp_path / "nan"
    nan.mkdir()
    (nan / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    with pytest.raises(ObjectsFolderError, match=r"bad\.obj: the mesh has non-finite vertices"):
        read_object(nan / "bad.obj")
    with pytest.raises(ObjectsFolderError, match="unsupported extension '.txt'"):
        read_object(tmp_path / "x.txt")


def test_pca_alignment_undoes_a_rotation():
    from useek.geometry.transforms import random_rotation

    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(2000, 3)) * [3.0, 1.5, 0.5]
    cloud[:, 0] += 0.8 * cloud[:, 0] ** 2 / 3  # skewed along every principal axis: signs are defined
    cloud[:, 1] += 0.5 * cloud[:, 1] ** 2 / 1.5
    R = pca_alignment(cloud)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    Q = random_rotation(rng)
    aligned = (cloud - cloud.mean(0)) @ R.T
    turned = cloud @ Q.T
    assert np.allclose((turned - turned.mean(0)) @ pca_alignment(turned).T, aligned, atol=1e-8)


def test_objects_folder_trains_end_to_end_and_is_scored_label_free(meshes, tmp_path, forget_name):
    from rich.console import Console

    from useek.pipeline import PipelineSettings, run_pipeline

    out = tmp_path / "run"
    s = PipelineSettings(
        data=out / "objects", category=NAME, out=out, objects=meshes, teacher_epochs=1, teacher_points=256, teacher_batch=4,
        student_epochs=1, student_batch=4, student_points=256, student_size="tiny", max_steps=2, progress=False,
    )
    summary = run_pipeline(s, Console(quiet=True))
    rows = {r["method"]: r for r in summary["label_free"]}
    assert set(rows) == {"useek", "teacher"} and len(summary["channels"]) == 8  # label-free: K = 8, all kept
    assert rows["useek"]["equivariance_error"] < 1e-5  # keypoints are input points: exact up to float32
    assert rows["teacher"]["equivariance_error"] > 100 * rows["useek"]["equivariance_error"]
    assert all(np.isfinite(rows[m]["consistency"]).all() and len(rows[m]["consistency"]) == 8 for m in rows)
    again = run_pipeline(s, Console(quiet=True))  # every stage reused, same numbers
    assert again["label_free"] == summary["label_free"]


def test_an_objects_root_is_reused_only_for_the_same_files_and_settings(meshes, tmp_path, forget_name):
    """Reuse is decided by the files' content, not the folder's path: adding, changing or
    removing an object makes the root stale; other settings do too."""
    from useek.data.objects_folder import objects_root_is_current

    folder = tmp_path / "objects"
    shutil.copytree(meshes, folder)
    build_objects_root(folder, NAME, tmp_path / "root", n_points=256, progress=False)
    assert objects_root_is_current(tmp_path / "root", folder, 256, "none", 0)
    assert not objects_root_is_current(tmp_path / "root", folder, 512, "none", 0)
    assert not objects_root_is_current(tmp_path / "root", folder, 256, "pca", 0)
    extra = sorted(folder.iterdir())[0]
    shutil.copy(extra, folder / "added.obj")
    assert not objects_root_is_current(tmp_path / "root", folder, 256, "none", 0)  # a file added under the same path
    (folder / "added.obj").unlink()
    assert objects_root_is_current(tmp_path / "root", folder, 256, "none", 0)
    extra.write_bytes(extra.read_bytes() + b"\n# changed\n")
    assert not objects_root_is_current(tmp_path / "root", folder, 256, "none", 0)
