"""Procedural categories: geometry, keypoints, conventions, determinism, data-set writing."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from useek.data.categories import get_category, procedural_categories
from useek.data.synthetic import GENERATORS, generate_shape, sample_annotated_cloud
from useek.data.synthetic import parts as P

CATEGORIES = ["airplane", "chair", "guitar", "knife", "mug"]
SEEDS = [0, 1, 2, 3]
SPREAD_SEEDS = range(20)

#: label of the graspable parts and how many of their smallest box extents must fit a Panda's
#: 8 cm opening (2: a bar the fingers close around; 1: a plate gripped across its thickness)
GRASPABLE = {"airplane": ("fuselage", 2), "guitar": ("neck", 2), "knife": ("handle", 2),
             "mug": ("handle", 2), "chair": ("back", 1)}
PANDA_OPENING = 0.08


@pytest.fixture(scope="module")
def shapes() -> dict[str, list]:
    """Twenty shapes per category, generated once for the whole module."""
    return {c: [generate_shape(c, s) for s in SPREAD_SEEDS] for c in CATEGORIES}


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean nearest-neighbour distance between two clouds."""
    return float(cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean()) / 2.0


def test_registry_matches_procedural_categories():
    assert sorted(GENERATORS) == sorted(procedural_categories()) == sorted(CATEGORIES)


def test_unknown_category_raises_naming_the_known_ones():
    with pytest.raises(ValueError, match="airplane"):
        generate_shape("banana", 0)
    with pytest.raises(ValueError, match="procedural"):
        generate_shape("bathtub", 0)


@pytest.mark.parametrize("category", CATEGORIES)
def test_keypoints_on_surface_and_ids_once(shapes, category):
    wanted = set(get_category(category).keypoint_names)
    for shape in shapes[category][: len(SEEDS)]:
        assert set(shape.keypoints) == wanted
        _, kps = shape.keypoint_array()
        diagonal = float(np.linalg.norm(shape.mesh.extents))
        _, dist, _ = trimesh.proximity.closest_point(shape.mesh, kps)
        assert dist.max() < 1e-3 * diagonal, (shape.seed, dist.max())
        # distinct positions: no two ids collapse onto one point
        gaps = np.linalg.norm(kps[:, None] - kps[None], axis=2) + np.eye(len(kps))
        assert gaps.min() > 1e-3 * diagonal


@pytest.mark.parametrize("category", CATEGORIES)
def test_parts_are_convex_and_watertight_and_union_is_closed(shapes, category):
    for shape in shapes[category][: len(SEEDS)]:
        assert len(shape.parts) == len(shape.part_labels) >= 3
        for part in shape.parts:
            assert part.is_watertight and part.is_convex and part.volume > 0
        assert shape.mesh.is_watertight
        assert shape.mesh.volume <= sum(p.volume for p in shape.parts) + 1e-12
        assert len(shape.mesh.split(only_watertight=False)) == 1, "parts should form one connected object"


@pytest.mark.parametrize("category", CATEGORIES)
def test_graspable_parts_fit_the_gripper(shapes, category):
    label, k = GRASPABLE[category]
    for shape in shapes[category]:
        chosen = [p for p, lab in zip(shape.parts, shape.part_labels) if lab == label]
        assert chosen, f"{category} has no {label!r} part"
        for part in chosen:
            extents = np.sort(part.bounding_box_oriented.primitive.extents)
            assert np.all(extents[:k] < PANDA_OPENING), (shape.seed, extents)
        if k == 2 and category != "mug":  # elongated bars: the whole bar, not only each piece
            group = trimesh.util.concatenate(chosen)
            assert np.sort(group.extents)[1] < PANDA_OPENING


METRIC_SIZE = {  # (axis, low, high) of the axis-aligned extent in metres
    "airplane": (0, 0.24, 0.52),
    "chair": (1, 0.19, 0.41),
    "guitar": (1, 0.47, 0.72),
    "knife": (1, 0.17, 0.36),
    "mug": (1, 0.079, 0.131),
}


@pytest.mark.parametrize("category", CATEGORIES)
def test_metric_sizes(shapes, category):
    axis, lo, hi = METRIC_SIZE[category]
    sizes = np.array([s.mesh.extents[axis] for s in shapes[category]])
    assert sizes.min() >= lo and sizes.max() <= hi, sizes


SPREAD = {  # parameter whose range over 20 seeds must cover at least this span
    "airplane": [("wing_span", 0.12), ("wing_sweep_deg", 20.0), ("wing_aspect_ratio", 3.0), ("wing_position", 0.12)],
    "chair": [("height", 0.1), ("back_tilt_deg", 10.0), ("seat_width_ratio", 0.25)],
    "guitar": [("length", 0.1), ("body_fraction", 0.07), ("lobe_separation", 0.2)],
    "knife": [("length", 0.08), ("blade_width", 0.015), ("blade_fraction", 0.08)],
    "mug": [("height", 0.025), ("bottom_radius", 0.01), ("handle_reach", 0.01)],
}
VARIANTS = {"airplane": "wing_mount", "chair": "back_style", "guitar": "style", "knife": "tip_style", "mug": "handle_shape"}


@pytest.mark.parametrize("category", CATEGORIES)
def test_parameters_vary_the_shapes(shapes, category):
    group = shapes[category]
    for name, span in SPREAD[category]:
        values = np.array([float(s.params[name]) for s in group])
        assert values.max() - values.min() >= span, (name, values)
    assert len({s.params[VARIANTS[category]] for s in group}) >= 2
    # overall proportions differ (a bounding-box aspect ratio spread)
    ext = np.array([np.sort(s.mesh.extents) for s in group])
    ratio = ext[:, 1] / ext[:, 2]
    assert ratio.max() / ratio.min() > 1.25, ratio
    a, _ = sample_annotated_cloud(group[0], 1024)
    b, _ = sample_annotated_cloud(group[1], 1024)
    assert group[0].params != group[1].params
    assert chamfer(a.points, b.points) > 0.01
    # the same semantic part moves between instances (one template cannot recover them all)
    kp = np.stack([sample_annotated_cloud(s, 256)[0].keypoints_xyz for s in group])
    assert np.linalg.norm(kp.std(axis=0), axis=1).mean() > 0.02


@pytest.mark.parametrize("category", CATEGORIES)
def test_same_seed_reproduces_exactly(category):
    a, b = generate_shape(category, 7), generate_shape(category, 7)
    assert a.params == b.params
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and np.array_equal(a.mesh.faces, b.mesh.faces)
    assert all(np.array_equal(p.vertices, q.vertices) for p, q in zip(a.parts, b.parts))
    ra, na = sample_annotated_cloud(a, 512, seed=3)
    rb, nb = sample_annotated_cloud(b, 512, seed=3)
    assert np.array_equal(ra.points, rb.points) and np.array_equal(ra.point_indices, rb.point_indices)
    assert np.array_equal(na.center, nb.center) and na.scale == nb.scale
    rc, _ = sample_annotated_cloud(a, 512, seed=4)
    assert not np.array_equal(ra.points, rc.points)


@pytest.mark.parametrize("category", CATEGORIES)
def test_cloud_is_annotated_in_keypointnet_frame(shapes, category):
    info = get_category(category)
    shape = shapes[category][0]
    rec, norm = sample_annotated_cloud(shape, 2048, seed=1)
    assert rec.points.dtype == np.float32 and rec.points.shape == (2048, 3)
    assert rec.class_id == info.class_id and rec.model_id == f"{category}-{shape.seed:06d}"
    lo, hi = rec.points.min(axis=0), rec.points.max(axis=0)
    assert np.allclose((lo + hi) / 2.0, 0.0, atol=1e-6)
    assert np.linalg.norm(hi - lo) == pytest.approx(1.0, abs=1e-5)
    assert np.array_equal(rec.points[rec.point_indices], rec.keypoints_xyz)
    assert len(set(rec.point_indices.tolist())) == len(rec.point_indices)
    assert sorted(rec.semantic_ids.tolist()) == sorted(info.keypoint_names)
    _, kps = shape.keypoint_array()
    assert np.allclose(norm.apply(kps), rec.keypoints_xyz, atol=1e-6)
    assert rec.select(info.eval_semantic_ids) is not None
    assert sample_annotated_cloud(shape, 64, model_id="x")[0].model_id == "x"


@pytest.mark.parametrize("category", CATEGORIES)
def test_canonical_conventions(shapes, category):
    for s in shapes[category]:
        k = s.keypoints
        if category == "airplane":
            assert k[0][2] < k[1][2] < k[2][2]  # nose (-z), cockpit, tail (+z)
            assert k[3][0] < k[4][0] < 0 < k[6][0] < k[5][0]  # left tip/root at -x, right at +x
            assert k[7][0] < 0 < k[8][0] and k[9][1] > k[2][1]  # tailplane tips, fin above the tail
            assert k[1][1] > k[0][1]
        elif category == "chair":
            assert k[0][1] > k[2][1] and k[1][1] > k[3][1]  # back top above the joint
            assert k[0][0] > 0 > k[1][0] and k[2][0] > 0 > k[3][0] and k[4][0] > 0 > k[5][0]
            assert k[4][2] < k[2][2] and k[5][2] < k[3][2]  # seat front at -z
            assert all(k[i][1] < k[4][1] for i in (17, 18, 19, 20))
            assert k[17][0] > 0 > k[20][0] and k[18][0] > 0 > k[19][0]
            assert k[17][2] < k[18][2] and k[20][2] < k[19][2]
        elif category == "guitar":
            ys = s.mesh.vertices[:, 1]
            assert k[0][1] > max(k[i][1] for i in range(1, 6)) and k[0][1] > ys.max() - 0.01
            assert k[2][0] > 0 > k[3][0] and k[4][0] > 0 > k[5][0]
            assert min(k[2][1], k[3][1]) > max(k[4][1], k[5][1])
        elif category == "knife":
            assert k[0][1] > k[2][1] > k[1][1] and k[0][1] > k[3][1] > k[1][1]
            assert k[2][2] > k[3][2]  # spine +z, edge -z
        elif category == "mug":
            assert all(k[i][2] < 0 for i in (8, 9, 10)) and k[9][2] < k[8][2]
            assert k[8][1] > k[9][1] > k[10][1]
            for top, bottom in ((0, 4), (1, 5), (2, 6), (3, 7)):
                assert k[top][1] > k[bottom][1]
            assert k[0][0] < 0 < k[1][0] and k[3][0] < 0 < k[2][0]
            assert k[0][2] < k[2][2] and k[1][2] < k[2][2] and k[0][2] < k[3][2]


def test_part_builders_are_convex_and_closed():
    pieces = [
        P.box((0.1, 0.02, 0.05), (0.0, 0.1, 0.0), P.rotation_x(0.3)),
        P.frustum((0, 0, 0), (0, 0.1, 0.02), (0.02, 0.01), 0.0),
        P.cylinder((0, 0, 0), (0.1, 0, 0), 0.01),
        P.ellipsoid((0, 0, 0), (0.01, 0.02, 0.03)),
        P.extrude(P.ellipse_polygon((0, 0), (0.02, 0.01)), 0.0, 0.01),
        *P.tube_chain([(0, 0, 0), (0, 0.05, 0.02), (0, 0.1, 0.0)], 0.005),
        *P.ring_wedges((0.03, 0.035), (0.035, 0.04), 0.0, 0.1, segments=8),
    ]
    for part in pieces:
        assert part.is_watertight and part.is_convex and part.volume > 0
    with pytest.raises(ValueError, match="span no volume"):
        P.hull([(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)])


def test_generate_dataset_writes_keypointnet_and_meshes(tmp_path):
    from useek.data.keypointnet import load_category, read_split
    from useek.data.synthetic.dataset import generate_dataset, load_procedural_parts, shape_seed

    report = generate_dataset("knife", 10, tmp_path, seed=5, n_points=512, workers=1, progress=False)
    assert report.count == 10 and sum(report.split_sizes.values()) == 10
    assert report.split_sizes == {"train": 7, "val": 1, "test": 2}
    data = load_category(tmp_path, "knife", semantic_ids=None)
    assert len(data) == 10
    first = data[0]
    assert first.points.shape == (512, 3)
    assert np.array_equal(first.points[first.point_indices], first.keypoints_xyz)
    keys = set(read_split(tmp_path, "train")) | set(read_split(tmp_path, "val")) | set(read_split(tmp_path, "test"))
    assert keys == {f"03624134-{m}" for m in report.model_ids}
    model_id = report.model_ids[0]
    parts, meta = load_procedural_parts(tmp_path, "03624134", model_id)
    assert meta["seed"] == shape_seed(5, 0) and meta["category"] == "knife"
    assert len(parts) == len(meta["part_labels"]) and all(p.is_convex and p.is_watertight for p in parts)
    shape = generate_shape("knife", meta["seed"])
    assert meta["params"] == json.loads(json.dumps(shape.params))
    norm_center, norm_scale = np.array(meta["normalization"]["center"]), meta["normalization"]["scale"]
    record = next(r for r in data if r.model_id == model_id)
    for sid, xyz in zip(record.semantic_ids, record.keypoints_xyz):
        metric = np.array(meta["keypoints"][str(int(sid))])
        assert np.allclose((metric - norm_center) / norm_scale, xyz, atol=1e-5)
    union = trimesh.load(tmp_path / "meshes" / "03624134" / model_id / "mesh.obj", force="mesh")
    assert union.is_watertight
    with pytest.raises(FileNotFoundError, match="no procedural shape 03624134/missing"):
        load_procedural_parts(tmp_path, "03624134", "missing")
    # same seed, same data set
    again = generate_dataset("knife", 10, tmp_path / "again", seed=5, n_points=512, workers=1, progress=False)
    assert again.model_ids == report.model_ids
    with pytest.raises(ValueError, match="procedural"):
        generate_dataset("bathtub", 2, tmp_path / "bad", workers=1, progress=False)
