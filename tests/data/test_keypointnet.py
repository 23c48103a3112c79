"""KeypointNet reader/writer: real-data checks (skip without ../shared/data) and synthetic round trips."""

from __future__ import annotations

import json
import pickle
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from useek.data import (
    DROP_REASONS,
    DataFormatError,
    KeypointDataset,
    KeypointShape,
    cloud_path,
    load_annotations,
    load_category,
    read_pcd,
    read_split,
    write_keypointnet,
    write_pcd,
)
from useek.data.categories import get_category

BATHTUB = "02808440"
AIRPLANE = "02691156"
KNIFE = get_category("knife").class_id


# ----------------------------------------------------------------------------------------------
# real data


@pytest.mark.realdata
@pytest.mark.parametrize(
    ("category", "class_id", "n_clouds"), [("bathtub", BATHTUB, 492), ("airplane", AIRPLANE, 13)]
)
def test_real_annotations_match_clouds(keypointnet_root, category, class_id, n_clouds):
    entries = load_annotations(keypointnet_root, category)
    checked = 0
    for entry in entries:
        path = cloud_path(keypointnet_root, entry["class_id"], entry["model_id"])
        if not path.is_file():
            continue
        points = read_pcd(path)
        assert points.dtype == np.float32 and points.shape == (2048, 3)
        idx = np.array([kp["pcd_info"]["point_index"] for kp in entry["keypoints"]])
        xyz = np.array([kp["xyz"] for kp in entry["keypoints"]])
        np.testing.assert_allclose(points[idx], xyz, rtol=0, atol=1e-5)
        checked += 1
    assert checked == n_clouds
    assert len(list((keypointnet_root / "pcds" / class_id).glob("*.pcd"))) == n_clouds


@pytest.mark.realdata
def test_real_bathtub_split_sizes(keypointnet_root):
    keys = {
        split: [k for k in read_split(keypointnet_root, split) if k.startswith(BATHTUB + "-")]
        for split in ("train", "val", "test")
    }
    assert {s: len(v) for s, v in keys.items()} == {"train": 344, "val": 49, "test": 99}
    union = set(keys["train"]) | set(keys["val"]) | set(keys["test"])
    assert len(union) == 492  # disjoint and complete
    annotated = {f"{e['class_id']}-{e['model_id']}" for e in load_annotations(keypointnet_root, "bathtub")}
    assert union == annotated


@pytest.mark.realdata
def test_real_bathtub_eval_filter_counts(keypointnet_root):
    # eval ids (8, 9, 10, 11): 489 of 492 keep each rim corner exactly once (DESIGN.md).
    expected = {"all": 489, "train": 341, "val": 49, "test": 99}
    split_sizes = {"all": 492, "train": 344, "val": 49, "test": 99}
    for split, count in expected.items():
        ds = load_category(keypointnet_root, "bathtub", split=split)
        assert len(ds) == count, split
        assert ds.semantic_ids == (8, 9, 10, 11)
        assert ds.dropped["no_cloud"] == 0
        assert ds.dropped["missing_or_repeated_ids"] == split_sizes[split] - count
        assert sum(ds.dropped.values()) + len(ds) == 492
        for shape in ds:
            assert shape.semantic_ids.tolist() == [8, 9, 10, 11]
            np.testing.assert_allclose(shape.points[shape.point_indices], shape.keypoints_xyz, atol=1e-5)
    arr = load_category(keypointnet_root, "bathtub", split="test").points_array()
    assert arr.shape == (99, 2048, 3) and arr.dtype == np.float32


@pytest.mark.realdata
def test_real_airplane_filter_counts(keypointnet_root):
    ds = load_category(keypointnet_root, "airplane", semantic_ids=(0, 2, 3, 5, 6))
    assert ds.dropped["no_cloud"] == 1022 - 13
    assert len(ds) == 12 and ds.dropped["missing_or_repeated_ids"] == 1
    counts = {s: len(load_category(keypointnet_root, "airplane", split=s)) for s in ("train", "val", "test")}
    assert counts == {"train": 10, "val": 0, "test": 2}  # of the 11 train / 2 test clouds
    everything = load_category(keypointnet_root, "airplane", semantic_ids=None)
    assert len(everything) == 13
    for shape in everything:
        assert np.all(np.diff(shape.semantic_ids) >= 0)


@pytest.mark.realdata
def test_real_pcd_rewrite_keeps_layout(keypointnet_root, tmp_path):
    for path in sorted((keypointnet_root / "pcds" / BATHTUB).glob("*.pcd"))[:3]:
        points = read_pcd(path)
        out = tmp_path / "copy.pcd"
        write_pcd(out, points)
        orig, ours = path.read_text().splitlines(), out.read_text().splitlines()
        assert orig[:10] == ours[:10]  # identical header
        assert [ln.split()[:3] for ln in orig[10:]] == [ln.split()[:3] for ln in ours[10:]]


@pytest.mark.realdata
def test_real_shapes_round_trip_through_writer(keypointnet_root, tmp_path):
    ds = load_category(keypointnet_root, "bathtub", semantic_ids=None)
    shapes = ds.shapes[:4]
    write_keypointnet(tmp_path, "bathtub", shapes, {"train": shapes[:3], "test": shapes[3:]})
    back = load_category(tmp_path, "bathtub", semantic_ids=None)
    _assert_same_shapes(back.shapes, shapes)
    assert len(load_category(tmp_path, "bathtub", split="train")) <= 3


# ----------------------------------------------------------------------------------------------
# synthetic data


def _shape(rng, model_id, ids=(0, 1, 2, 3), n=64, class_id=KNIFE) -> KeypointShape:
    points = rng.normal(size=(n, 3)).astype(np.float32) * np.float32(0.3)
    idx = rng.choice(n, size=len(ids), replace=False).astype(np.int64)
    return KeypointShape(
        class_id=class_id,
        model_id=model_id,
        points=points,
        semantic_ids=np.asarray(ids, dtype=np.int64),
        point_indices=idx,
        keypoints_xyz=points[idx].copy(),
    )


def _assert_same_shapes(got, want):
    assert [s.key for s in got] == [s.key for s in want]
    for a, b in zip(got, want):
        assert a.points.dtype == np.float32 and a.keypoints_xyz.dtype == np.float32
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_array_equal(a.semantic_ids, b.semantic_ids)
        np.testing.assert_array_equal(a.point_indices, b.point_indices)
        np.testing.assert_array_equal(a.keypoints_xyz, np.asarray(b.keypoints_xyz, dtype=np.float32))


@pytest.fixture
def knife_set(tmp_path):
    rng = np.random.default_rng(0)
    shapes = [
        _shape(rng, "aaa1"),
        _shape(rng, "bbb2", n=100),
        _shape(rng, "ccc3", ids=(0, 1, 3)),  # lacks eval id 2
        _shape(rng, "ddd4", ids=(0, 1, 1, 2)),  # repeats eval id 1
        _shape(rng, "eee5"),
    ]
    # awkward values: tiny, large, negative zero; all must come back bit-exact
    shapes[0].points[0] = [1e-8, -0.0, 123456.79]
    shapes[0].points[1] = [np.float32(1) / 3, -2.5e-5, 7.0]
    shapes[0].keypoints_xyz = shapes[0].points[shapes[0].point_indices].copy()
    splits = {"train": [shapes[0], shapes[2], shapes[3]], "val": [shapes[1]], "test": [shapes[4].key]}
    write_keypointnet(tmp_path, "knife", shapes, splits)
    return tmp_path, shapes


def test_round_trip_all_keypoints_exact(knife_set):
    root, shapes = knife_set
    ds = load_category(root, "knife", semantic_ids=None)
    assert isinstance(ds, KeypointDataset) and ds.split == "all" and ds.category == "knife"
    assert ds.dropped == dict.fromkeys(DROP_REASONS, 0)
    _assert_same_shapes(ds.shapes, shapes)


def test_round_trip_eval_ids_and_drop_counts(knife_set):
    root, shapes = knife_set
    ds = load_category(root, "knife")  # eval ids (0, 1, 2)
    assert ds.semantic_ids == (0, 1, 2)
    assert ds.keys() == [shapes[i].key for i in (0, 1, 4)]
    assert ds.dropped == {"not_in_split": 0, "no_cloud": 0, "missing_or_repeated_ids": 2}
    for got, want in zip(ds, [shapes[0], shapes[1], shapes[4]]):
        sel = want.select((0, 1, 2))
        np.testing.assert_array_equal(got.point_indices, sel.point_indices)
        np.testing.assert_array_equal(got.keypoints_xyz, sel.keypoints_xyz)
    # explicit order is honoured
    ds = load_category(root, "knife", semantic_ids=[2, 0])
    assert all(s.semantic_ids.tolist() == [2, 0] for s in ds)
    assert ds.keypoints_array().shape == (4, 2, 3)  # ddd4 repeats only id 1


def test_splits_and_not_in_split(knife_set):
    root, shapes = knife_set
    train = load_category(root, "knife", split="train", semantic_ids=None)
    assert train.keys() == [shapes[i].key for i in (0, 2, 3)]
    assert train.dropped["not_in_split"] == 2
    train_eval = load_category(root, "knife", split="train")
    assert len(train_eval) == 1
    assert train_eval.dropped == {"not_in_split": 2, "no_cloud": 0, "missing_or_repeated_ids": 2}
    assert len(load_category(root, "knife", split="val")) == 1
    assert load_category(root, "knife", split="test").keys() == [shapes[4].key]
    assert read_split(root, "val") == [shapes[1].key]


def test_written_json_is_official_format(knife_set):
    root, shapes = knife_set
    data = json.loads((root / "annotations" / "knife.json").read_text())
    assert [e["model_id"] for e in data] == [s.model_id for s in shapes]
    entry = data[0]
    assert set(entry) == {"class_id", "model_id", "keypoints", "symmetries"}
    assert entry["symmetries"] == {}
    kp = entry["keypoints"][0]
    assert set(kp) == {"xyz", "rgb", "semantic_id", "pcd_info"}
    assert kp["rgb"] == [255, 255, 255] and set(kp["pcd_info"]) == {"point_index"}
    header = (root / "pcds" / KNIFE / "aaa1.pcd").read_text().splitlines()[:10]
    assert header[1:4] == ["FIELDS x y z rgb", "SIZE 4 4 4 4", "TYPE F F F U"]
    assert header[9] == "DATA ascii"
    leftovers = [p for p in root.rglob("*") if p.name.endswith(".tmp")]
    assert leftovers == []


def test_reader_accepts_mesh_info_and_no_symmetries(tmp_path):
    rng = np.random.default_rng(1)
    shape = _shape(rng, "m1", ids=(5, 1))
    write_pcd(cloud_path(tmp_path, KNIFE, "m1"), shape.points, precision=None)
    entry = {
        "class_id": KNIFE,
        "model_id": "m1",
        "keypoints": [
            {
                "xyz": shape.keypoints_xyz[k].tolist(),
                "rgb": [255, 255, 255],
                "semantic_id": int(shape.semantic_ids[k]),
                "pcd_info": {"point_index": int(shape.point_indices[k])},
                "mesh_info": {"face_index": 3, "face_uv": [0.2, 0.3, 0.5]},
            }
            for k in range(2)
        ],
    }
    (tmp_path / "annotations").mkdir()
    (tmp_path / "annotations" / "knife.json").write_text(json.dumps([entry]))
    ds = load_category(tmp_path, "knife", semantic_ids=None)
    assert ds[0].semantic_ids.tolist() == [1, 5]  # sorted by semantic id
    assert ds[0].point_indices.tolist() == [shape.point_indices[1], shape.point_indices[0]]


def test_splits_merge_keeps_other_categories(tmp_path):
    rng = np.random.default_rng(2)
    split_dir = tmp_path / "splits"
    split_dir.mkdir()
    (split_dir / "train.txt").write_text(f"02691156-zzz\n{KNIFE}-stale\n02691156-aaa\n")
    (split_dir / "val.txt").write_text(f"{KNIFE}-stale2\n")
    knives = [_shape(rng, "k1"), _shape(rng, "k2")]
    write_keypointnet(tmp_path, "knife", knives, {"train": [knives[1], knives[0]]})
    assert (split_dir / "train.txt").read_text().splitlines() == [
        "02691156-aaa",
        "02691156-zzz",
        f"{KNIFE}-k1",
        f"{KNIFE}-k2",
    ]
    assert (split_dir / "val.txt").read_text() == ""
    assert (split_dir / "test.txt").read_text() == ""
    # writing another category keeps the knives; the result does not depend on the order
    mugs = [_shape(rng, "u1", class_id=get_category("mug").class_id)]
    write_keypointnet(tmp_path, "mug", mugs, {"test": mugs})
    first = {s: (split_dir / f"{s}.txt").read_text() for s in ("train", "val", "test")}
    write_keypointnet(tmp_path, "knife", knives, {"train": knives})
    assert {s: (split_dir / f"{s}.txt").read_text() for s in ("train", "val", "test")} == first
    assert read_split(tmp_path, "test") == [mugs[0].key]
    # rewriting replaces this class's lines
    write_keypointnet(tmp_path, "knife", knives, {"val": knives[:1]})
    assert f"{KNIFE}-k1" in read_split(tmp_path, "val")
    assert not [k for k in read_split(tmp_path, "train") if k.startswith(KNIFE)]


def test_missing_cloud_handling(knife_set):
    root, shapes = knife_set
    cloud_path(root, KNIFE, "bbb2").unlink()
    ds = load_category(root, "knife", semantic_ids=None)
    assert len(ds) == 4 and ds.dropped["no_cloud"] == 1
    kept = load_category(root, "knife", semantic_ids=None, require_cloud=False)
    assert len(kept) == 5 and kept[1].points.shape == (0, 3)
    with pytest.raises(ValueError, match="differ in size"):
        kept.points_array()


def _rewrite_json(root, edit):
    path = root / "annotations" / "knife.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    return path


def test_xyz_mismatch_and_index_out_of_range(knife_set):
    root, _ = knife_set

    def shift(data):
        data[1]["keypoints"][0]["xyz"][0] += 1e-3

    _rewrite_json(root, shift)
    with pytest.raises(DataFormatError, match=r"knife\.json.*entry 1.*bbb2\.pcd") as info:
        load_category(root, "knife", semantic_ids=None)
    assert info.value.path.name == "knife.json"

    def out_of_range(data):
        data[1]["keypoints"][0]["xyz"][0] -= 1e-3
        data[0]["keypoints"][2]["pcd_info"]["point_index"] = 64

    _rewrite_json(root, out_of_range)
    with pytest.raises(DataFormatError, match=r"entry 0.*point_index 64.*64 points"):
        load_category(root, "knife", semantic_ids=None)


def test_small_xyz_differences_are_tolerated(knife_set):
    root, _ = knife_set

    def nudge(data):
        data[0]["keypoints"][0]["xyz"][1] += 5e-5

    _rewrite_json(root, nudge)
    assert len(load_category(root, "knife", semantic_ids=None)) == 5


def test_json_syntax_error_has_line_and_column(tmp_path):
    (tmp_path / "annotations").mkdir()
    path = tmp_path / "annotations" / "knife.json"
    path.write_text('[\n  {"class_id": "03624134",\n   "model_id": ,\n}]\n')
    with pytest.raises(DataFormatError, match="line 3, column 16: invalid JSON") as info:
        load_annotations(tmp_path, "knife")
    err = info.value
    assert err.line == 3 and err.column == 16
    assert str(path) in str(err) and "line 3, column 16" in str(err)
    path.write_bytes(b'[{"a": "\xff\xfe"}]')
    with pytest.raises(DataFormatError, match="UTF-8"):
        load_annotations(tmp_path, "knife")


_GOOD_KP = {"xyz": [0.1, 0.2, 0.3], "semantic_id": 0, "pcd_info": {"point_index": 3}}


def _one(keypoint) -> dict:
    return {"class_id": KNIFE, "model_id": "m", "keypoints": [keypoint]}


@pytest.mark.parametrize(
    ("entry", "needle"),
    [
        ({"class_id": KNIFE, "keypoints": [_GOOD_KP]}, "missing 'model_id'"),
        ({"class_id": KNIFE, "model_id": "m"}, "missing 'keypoints'"),
        ({"class_id": KNIFE, "model_id": "m", "keypoints": {}}, "'keypoints' must be a list"),
        ({"class_id": KNIFE, "model_id": 7, "keypoints": []}, "'model_id' must be a string"),
        ({"class_id": KNIFE, "model_id": "../evil", "keypoints": []}, "not a valid identifier"),
        (_one({"semantic_id": 0, "pcd_info": {"point_index": 1}}), "missing 'xyz'"),
        (_one(dict(_GOOD_KP, xyz=[0.1, 0.2])), "'xyz' must be"),
        (_one(dict(_GOOD_KP, xyz=[0.1, "a", 0.2])), "'xyz' must be"),
        (_one(dict(_GOOD_KP, xyz=[0.1, 10**400, 0.2])), "'xyz' must be"),
        (_one(dict(_GOOD_KP, semantic_id="0")), "'semantic_id' must be"),
        (_one(dict(_GOOD_KP, semantic_id=True)), "'semantic_id' must be"),
        (_one(dict(_GOOD_KP, pcd_info={})), "point_index"),
        (_one(dict(_GOOD_KP, pcd_info={"point_index": -1})), "non-negative"),
        (_one(dict(_GOOD_KP, pcd_info={"point_index": 1.5})), "non-negative"),
        (_one(dict(_GOOD_KP, pcd_info={"point_index": 2**70})), "non-negative"),
        (_one("kp"), "keypoint 0: expected an object"),
    ],
)
def test_schema_errors_name_file_and_entry(tmp_path, entry, needle):
    good = {"class_id": KNIFE, "model_id": "ok", "keypoints": [_GOOD_KP]}
    (tmp_path / "annotations").mkdir()
    (tmp_path / "annotations" / "knife.json").write_text(json.dumps([good, entry]))
    with pytest.raises(DataFormatError, match="knife.json") as info:
        load_annotations(tmp_path, "knife")
    assert "entry 1" in str(info.value) and needle in str(info.value)


def test_schema_top_level_and_duplicates(tmp_path):
    (tmp_path / "annotations").mkdir()
    path = tmp_path / "annotations" / "knife.json"
    path.write_text(json.dumps({"class_id": KNIFE}))
    with pytest.raises(DataFormatError, match="expected a JSON list"):
        load_annotations(tmp_path, "knife")
    entry = {"class_id": KNIFE, "model_id": "a", "keypoints": []}
    path.write_text(json.dumps([entry, entry]))
    with pytest.raises(DataFormatError, match="entry 1.*duplicate"):
        load_annotations(tmp_path, "knife")
    path.write_text('[{"class_id": "1", "model_id": "a", "keypoints": [{"xyz": [NaN, 0, 0], '
                    '"semantic_id": 0, "pcd_info": {"point_index": 0}}]}]')
    with pytest.raises(DataFormatError, match="finite"):
        load_annotations(tmp_path, "knife")


def test_argument_errors(knife_set):
    root, _ = knife_set
    with pytest.raises(ValueError, match="split"):
        read_split(root, "training")
    with pytest.raises(ValueError, match="split"):
        load_category(root, "knife", split="dev")
    with pytest.raises(ValueError, match="semantic_ids"):
        load_category(root, "knife", semantic_ids="all")
    with pytest.raises(ValueError, match="repeat"):
        load_category(root, "knife", semantic_ids=[1, 1])
    with pytest.raises(FileNotFoundError, match="no annotation file for category 'guitar'"):
        load_category(root, "guitar")
    (root / "annotations" / "bottle.json").write_text("[]")
    with pytest.raises(ValueError, match="no evaluation semantic ids"):
        load_category(root, "bottle")
    assert len(load_category(root, "bottle", semantic_ids=None)) == 0
    (root / "splits" / "test.txt").write_text("good-key\nno_dash_here\n")
    with pytest.raises(DataFormatError, match="line 2"):
        read_split(root, "test")


def test_writer_rejects_bad_input(tmp_path):
    rng = np.random.default_rng(3)
    a, b = _shape(rng, "a"), _shape(rng, "b")
    with pytest.raises(ValueError, match="class id"):
        write_keypointnet(tmp_path, "knife", [a, _shape(rng, "c", class_id="02691156")], {})
    with pytest.raises(ValueError, match="class id"):
        write_keypointnet(tmp_path, "airplane", [a], {})
    with pytest.raises(ValueError, match="twice"):
        write_keypointnet(tmp_path, "knife", [a, _shape(rng, "a")], {})
    with pytest.raises(ValueError, match="unknown split"):
        write_keypointnet(tmp_path, "knife", [a, b], {"dev": [a]})
    with pytest.raises(ValueError, match="not among"):
        write_keypointnet(tmp_path, "knife", [a], {"train": [b]})
    with pytest.raises(ValueError, match="both split"):
        write_keypointnet(tmp_path, "knife", [a, b], {"train": [a], "test": [a]})
    off = _shape(rng, "off")
    off.keypoints_xyz = off.keypoints_xyz + 0.01
    with pytest.raises(ValueError, match="away from points"):
        write_keypointnet(tmp_path, "knife", [off], {})
    bad = _shape(rng, "bad")
    bad.points = bad.points.copy()
    bad.points[5, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        write_keypointnet(tmp_path, "knife", [bad], {})
    evil = _shape(rng, "../../x")
    with pytest.raises(ValueError, match="identifier"):
        write_keypointnet(tmp_path, "knife", [evil], {})
    assert not (tmp_path / "annotations").exists()  # nothing written on invalid input


def test_dataset_container():
    rng = np.random.default_rng(4)
    shapes = [_shape(rng, "a"), _shape(rng, "b")]
    ds = KeypointDataset("knife", "all", shapes)
    assert len(ds) == 2 and ds[1] is shapes[1] and list(ds) == shapes and ds[:1] == shapes[:1]
    assert ds.points_array().shape == (2, 64, 3)
    assert ds.dropped == dict.fromkeys(DROP_REASONS, 0)
    with pytest.raises(ValueError, match="empty"):
        KeypointDataset("knife", "all").points_array()


def test_error_is_value_error_and_picklable(tmp_path):
    err = DataFormatError("bad token", tmp_path / "f.pcd", line=3, column=2)
    assert isinstance(err, ValueError)
    assert str(err) == f"{tmp_path / 'f.pcd'}, line 3, column 2: bad token"
    again = pickle.loads(pickle.dumps(err))
    assert str(again) == str(err) and again.line == 3
    assert str(DataFormatError("plain")) == "plain"


_FINITE32 = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=20, deadline=None)
@given(
    clouds=st.lists(
        st.integers(1, 30).flatmap(lambda n: arrays(np.float32, (n, 3), elements=_FINITE32)),
        min_size=1,
        max_size=3,
    ),
    seed=st.integers(0, 2**16),
)
def test_property_writer_reader_round_trip(tmp_path_factory, clouds, seed):
    rng = np.random.default_rng(seed)
    root = tmp_path_factory.mktemp("kpn")
    shapes = []
    for i, points in enumerate(clouds):
        g = int(rng.integers(0, 5))
        idx = rng.integers(0, points.shape[0], size=g)
        ids = np.sort(rng.choice(20, size=g, replace=False))
        shapes.append(KeypointShape(KNIFE, f"m{i}", points, ids, idx, points[idx].copy()))
    write_keypointnet(root, "knife", shapes, {"test": shapes[:1]})
    back = load_category(root, "knife", semantic_ids=None)
    _assert_same_shapes(back.shapes, shapes)
    assert load_category(root, "knife", split="test", semantic_ids=None).keys() == [shapes[0].key]
