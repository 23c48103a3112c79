"""PCD reader/writer and the extension-dispatched cloud readers/writers."""

from __future__ import annotations

import os
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from useek.data import DataFormatError, read_cloud, read_pcd, read_pcd_header, write_cloud, write_pcd

HEADER = (
    "VERSION .7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n"
    "WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
)
ROWS = ["0.000516 0.090109 0.312657 16777215", "-0.1 0.2 -0.3 16777215", "1 2 3 0"]
CASES = [
    (".pcd", False),
    (".pcd", True),
    (".ply", False),
    (".ply", True),
    (".npy", False),
    (".xyz", False),
    (".txt", False),
]


def _cloud(seed=0, n=50) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 3)).astype(np.float32)


def _write(path: Path, text: str | bytes) -> Path:
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    return path


# ----------------------------------------------------------------------------------------------
# PCD


def test_pcd_ascii_layout_and_values(tmp_path):
    pts = np.array([[0.000516, 0.090109, 0.312657], [-1.5, 2.25, 1e-7]], dtype=np.float32)
    path = tmp_path / "a.pcd"
    write_pcd(path, pts)
    text = path.read_text()
    assert text == HEADER.format(n=2, data="ascii") + (
        "0.000516 0.090109 0.312657 16777215\n-1.500000 2.250000 0.000000 16777215\n"
    )
    back = read_pcd(path)
    assert back.dtype == np.float32 and back.shape == (2, 3)
    np.testing.assert_allclose(back, pts, atol=5e-7)
    write_pcd(path, pts, rgb=None)
    assert path.read_text().splitlines()[1:4] == ["FIELDS x y z", "SIZE 4 4 4", "TYPE F F F"]
    np.testing.assert_allclose(read_pcd(path), pts, atol=5e-7)


def test_pcd_binary_and_exact_ascii_round_trip(tmp_path):
    pts = _cloud(1, 300)
    pts[0] = [1e-30, -3.4e38, 123456.789]
    for kwargs in ({"binary": True}, {"precision": None}, {"binary": True, "rgb": None}):
        path = tmp_path / "b.pcd"
        write_pcd(path, pts, **kwargs)
        np.testing.assert_array_equal(read_pcd(path), pts)
    header = read_pcd_header(path)
    assert header.data == "binary" and header.fields == ("x", "y", "z") and header.points == 300


def test_pcd_reads_other_layouts(tmp_path):
    # comments, extra fields with COUNT > 1, doubles, organised cloud, field order, CRLF
    text = (
        "# .PCD v0.7 - Point Cloud Data file format\r\nVERSION 0.7\r\nFIELDS normal z y x\r\n"
        "SIZE 4 8 4 4\r\nTYPE F F F F\r\nCOUNT 3 1 1 1\r\nWIDTH 2\r\nHEIGHT 2\r\n"
        "POINTS 4\r\nDATA ascii\r\n"
        + "".join(f"0 0 1 {i + 0.5} {i} {-i}\r\n" for i in range(4))
    )
    got = read_pcd(_write(tmp_path / "o.pcd", text))
    np.testing.assert_array_equal(got, [[-i, i, i + 0.5] for i in range(4)])
    # binary with a double x and an int field
    rec = np.zeros(3, dtype=[("i", "<i2"), ("x", "<f8"), ("y", "<f4"), ("z", "<f4")])
    rec["x"], rec["y"], rec["z"] = [1, 2, 3], [4, 5, 6], [7, 8, 9]
    head = "FIELDS i x y z\nSIZE 2 8 4 4\nTYPE I F F F\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary\n"
    got = read_pcd(_write(tmp_path / "d.pcd", head.encode() + rec.tobytes()))
    np.testing.assert_array_equal(got, [[1, 4, 7], [2, 5, 8], [3, 6, 9]])
    # empty but valid
    assert read_pcd(_write(tmp_path / "e.pcd", HEADER.format(n=0, data="ascii"))).shape == (0, 3)


def test_pcd_binary_compressed_from_open3d(tmp_path):
    o3d = pytest.importorskip("open3d")
    pts = _cloud(2, 500)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
    path = str(tmp_path / "c.pcd")
    assert o3d.io.write_point_cloud(path, cloud, compressed=True)
    assert read_pcd_header(path).data == "binary_compressed"
    np.testing.assert_array_equal(read_pcd(path), pts)
    # and open3d reads ours
    write_pcd(tmp_path / "ours.pcd", pts, binary=True)
    np.testing.assert_allclose(np.asarray(o3d.io.read_point_cloud(str(tmp_path / "ours.pcd")).points), pts)


def test_pcd_binary_compressed_without_pypcd4_names_it(tmp_path, monkeypatch):
    import sys

    path = _write(tmp_path / "c.pcd", HEADER.format(n=1, data="binary_compressed").encode() + b"\0" * 8)
    monkeypatch.setitem(sys.modules, "pypcd4", None)  # import pypcd4 -> ImportError
    with pytest.raises(DataFormatError, match="pypcd4") as info:
        read_pcd(path)
    assert str(path) in str(info.value) and "useek[pcd]" in info.value.reason


def test_pcd_binary_compressed_through_pypcd4(tmp_path):
    pypcd4 = pytest.importorskip("pypcd4")
    pts = np.repeat(_cloud(9, 30), 10, axis=0)  # compressible (pypcd4 falls back to binary otherwise)
    rgb = np.zeros(300, dtype=np.float32)
    cloud = pypcd4.PointCloud.from_xyzrgb_points(np.column_stack([pts, rgb]))
    path = tmp_path / "p.pcd"
    cloud.save(path, encoding=pypcd4.Encoding.BINARY_COMPRESSED)
    assert read_pcd_header(path).data == "binary_compressed"
    np.testing.assert_array_equal(read_pcd(path), pts)
    raw = path.read_bytes()
    err = _bad_pcd(tmp_path, raw[:-10])
    assert "truncated" in err.reason


def test_off_through_trimesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    pts = _cloud(10, 30)
    write_cloud(tmp_path / "a.off", pts)
    np.testing.assert_array_equal(read_cloud(tmp_path / "a.off"), pts)
    mesh = trimesh.creation.box()
    path = _write(tmp_path / "box.off", mesh.export(file_type="off"))
    np.testing.assert_allclose(read_cloud(path), mesh.vertices.astype(np.float32))
    with pytest.raises(DataFormatError, match="bad.off"):
        read_cloud(_write(tmp_path / "bad.off", "OFF\n3 1 0\n0 0\n"))
    with pytest.raises(ValueError, match="text format"):
        write_cloud(tmp_path / "e.off", pts, binary=True)


def _bad_pcd(tmp_path, text) -> DataFormatError:
    path = _write(tmp_path / "bad.pcd", text)
    with pytest.raises(DataFormatError, match=re.escape(str(path))) as info:
        read_pcd(path)
    assert str(path) in str(info.value)
    return info.value


def test_pcd_header_errors(tmp_path):
    good = HEADER.format(n=3, data="ascii") + "\n".join(ROWS) + "\n"
    assert read_pcd(_write(tmp_path / "ok.pcd", good)).shape == (3, 3)
    err = _bad_pcd(tmp_path, good.replace("SIZE 4 4 4 4\n", ""))
    assert "SIZE" in err.reason
    err = _bad_pcd(tmp_path, good.replace("DATA ascii\n", ""))
    assert "not a PCD" in err.reason or "DATA" in err.reason
    err = _bad_pcd(tmp_path, good.replace("POINTS 3", "POINTS 4"))
    assert err.line == 9 and "WIDTH" in err.reason
    err = _bad_pcd(tmp_path, good.replace("FIELDS x y z rgb", "FIELDS a b c rgb"))
    assert "'x'" in err.reason and err.line == 2
    err = _bad_pcd(tmp_path, good.replace("TYPE F F F U", "TYPE F F F"))
    assert "TYPE has 3 entries" in err.reason
    err = _bad_pcd(tmp_path, good.replace("SIZE 4 4 4 4", "SIZE 4 4 3 4"))
    assert "SIZE 3" in err.reason
    err = _bad_pcd(tmp_path, good.replace("WIDTH 3", "WIDTH three"))
    assert err.line == 6
    err = _bad_pcd(tmp_path, good.replace("DATA ascii", "DATA utf16"))
    assert err.line == 10
    err = _bad_pcd(tmp_path, "VERSION .7\nFIELDS x y z\nFIELDS x y z\n")
    assert "twice" in err.reason and err.line == 3


def test_pcd_ascii_data_errors_have_line_numbers(tmp_path):
    head = HEADER.format(n=3, data="ascii")
    err = _bad_pcd(tmp_path, head + "0 0 0 1\n0 abc 0 1\n0 0 0 1\n")
    assert err.line == 12 and "'abc'" in err.reason and "line 12" in str(err)
    err = _bad_pcd(tmp_path, head + "0 0 0 1\n0 0 0 1\n0 0 0\n")
    assert err.line == 13 and "expected 4 values" in err.reason
    err = _bad_pcd(tmp_path, head + "0 0 0 1\n0 0 0 1\n")  # POINTS mismatch (fewer)
    assert "POINTS says 3" in err.reason
    err = _bad_pcd(tmp_path, head + "0 0 0 1\n" * 4)  # POINTS mismatch (more)
    assert "POINTS says 3" in err.reason and err.line == 14
    err = _bad_pcd(tmp_path, head + "0 0 0 1\n0 nan 0 1\n0 0 0 1\n")
    assert err.line == 12 and "NaN" in err.reason
    err = _bad_pcd(tmp_path, head + "0 0 0 1\n\n0 0 0 1\n0 0 inf 1\n")  # blank lines keep numbering
    assert err.line == 14
    err = _bad_pcd(tmp_path, head + "0 0 0 1\n0 0 0 1\n0 0 1e39 1\n")
    assert "float32" in err.reason
    err = _bad_pcd(tmp_path, head.encode() + b"0 0 0 1\n0 \xff 0 1\n0 0 0 1\n")
    assert err.line == 12 and "ASCII" in err.reason


def test_pcd_binary_errors(tmp_path):
    pts = _cloud(3, 10)
    path = tmp_path / "b.pcd"
    write_pcd(path, pts, binary=True)
    raw = path.read_bytes()
    err = _bad_pcd(tmp_path, raw[:-5])
    assert "truncated" in err.reason
    err = _bad_pcd(tmp_path, raw + b"\x01\x02\x03\x04")
    assert "after the 10 point(s)" in err.reason
    assert read_pcd(_write(tmp_path / "nl.pcd", raw + b"\n")).shape == (10, 3)  # trailing newline is fine
    bad = np.frombuffer(raw[-160:], dtype="<f4").copy()
    bad[4] = np.inf
    err = _bad_pcd(tmp_path, raw[:-160] + bad.tobytes())
    assert "NaN or infinite" in err.reason
    compressed = HEADER.format(n=10, data="binary_compressed").encode()
    compressed += struct.pack("<II", 5, 160) + b"\x1f" * 5
    err = _bad_pcd(tmp_path, compressed)
    assert "corrupt" in err.reason or "decompresses" in err.reason


def test_pcd_missing_file_and_bad_writer_input(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pcd: no such file"):
        read_pcd(tmp_path / "nope.pcd")
    with pytest.raises(DataFormatError, match="not a regular file"):
        read_pcd(tmp_path)
    for bad in (np.zeros((3, 2)), np.array([[0, np.nan, 0]]), [[1e39, 0, 0]]):
        with pytest.raises(DataFormatError, match="x.pcd"):
            write_pcd(tmp_path / "x.pcd", bad)
    with pytest.raises(DataFormatError, match="rgb"):
        write_pcd(tmp_path / "x.pcd", _cloud(), rgb=-1)
    assert not (tmp_path / "x.pcd").exists()


# ----------------------------------------------------------------------------------------------
# cloud_io round trips and formats


@pytest.mark.parametrize(("ext", "binary"), CASES)
def test_cloud_round_trip_exact(tmp_path, ext, binary):
    pts = _cloud(4, 200)
    pts[:3] = [[1e-8, -0.0, 3e38], [-1e-38, 1 / 3, 12345678.0], [0, 0, 0]]
    path = tmp_path / f"c{ext}"
    write_cloud(path, pts, binary=binary)
    back = read_cloud(path)
    assert back.dtype == np.float32 and back.shape == (200, 3)
    np.testing.assert_array_equal(back, pts)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary files left


def test_extension_is_case_insensitive_and_path_types(tmp_path):
    pts = _cloud(5, 5)
    write_cloud(str(tmp_path / "A.PLY"), pts)
    np.testing.assert_array_equal(read_cloud(os.fspath(tmp_path / "A.PLY")), pts)


def test_npy_variants(tmp_path):
    wide = np.arange(20, dtype=np.int32).reshape(4, 5)
    np.save(tmp_path / "w.npy", wide)
    np.testing.assert_array_equal(read_cloud(tmp_path / "w.npy"), wide[:, :3].astype(np.float32))
    np.save(tmp_path / "f.npy", np.asfortranarray(_cloud(6, 7).astype(">f8")))
    np.testing.assert_array_equal(read_cloud(tmp_path / "f.npy"), _cloud(6, 7))
    obj = np.empty((2, 3), dtype=object)
    obj[:] = 1.0
    np.save(tmp_path / "o.npy", obj, allow_pickle=True)
    with pytest.raises(DataFormatError, match="pickles are refused"):
        read_cloud(tmp_path / "o.npy")
    wrong = [("two.npy", np.zeros((5, 2))), ("flat.npy", np.zeros(3)), ("b.npy", np.ones((2, 3), bool))]
    for name, arr in wrong:
        np.save(tmp_path / name, arr)
        with pytest.raises(DataFormatError, match=name):
            read_cloud(tmp_path / name)
    np.save(tmp_path / "empty.npy", np.zeros((0, 3)))
    with pytest.raises(DataFormatError, match="empty"):
        read_cloud(tmp_path / "empty.npy")
    raw = (tmp_path / "w.npy").read_bytes()
    _write(tmp_path / "t.npy", raw[:-8])
    with pytest.raises(DataFormatError, match="truncated"):
        read_cloud(tmp_path / "t.npy")
    np.savez(tmp_path / "z.npz", a=wide)
    os.replace(tmp_path / "z.npz", tmp_path / "z.npy")
    with pytest.raises(DataFormatError, match="z.npy"):
        read_cloud(tmp_path / "z.npy")
    np.save(tmp_path / "nan.npy", np.array([[0, 0, 0], [0, np.nan, 1.0]]))
    with pytest.raises(DataFormatError, match="NaN"):
        read_cloud(tmp_path / "nan.npy")


def test_text_variants(tmp_path):
    text = "# x y z r\n1,2,3,red\n\n  4.5 , -6 ,7e-1 # inline\n8\t9\t10\t11\t12\n"
    got = read_cloud(_write(tmp_path / "a.xyz", text))
    np.testing.assert_array_equal(got, np.float32([[1, 2, 3], [4.5, -6, 0.7], [8, 9, 10]]))
    for body, line, needle in [
        ("1 2 3\n1 2\n", 2, "at least 3"),
        ("1 2 3\n# c\n1 x 3\n", 3, "'x'"),
        ("1,,3\n", 1, "non-numeric"),
        ("1 2 3\n1 2 nan\n", 2, "NaN"),
        ("1 2 1_0\n", 1, "'1_0'"),
    ]:
        with pytest.raises(DataFormatError, match=re.escape(needle)) as info:
            read_cloud(_write(tmp_path / "b.txt", body))
        assert info.value.line == line and needle in info.value.reason, body
    with pytest.raises(DataFormatError, match="empty"):
        read_cloud(_write(tmp_path / "c.txt", "# nothing\n\n"))
    with pytest.raises(DataFormatError, match="UTF-8"):
        read_cloud(_write(tmp_path / "d.txt", b"1 2 3\n\xff\xfe\n"))
    with pytest.raises(ValueError, match="text format"):
        write_cloud(tmp_path / "e.xyz", _cloud(), binary=True)


def test_ply_interop_with_trimesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    pts = _cloud(7, 40)
    for encoding in ("binary", "ascii"):
        path = tmp_path / f"t_{encoding}.ply"
        path.write_bytes(trimesh.PointCloud(pts).export(file_type="ply", encoding=encoding))
        np.testing.assert_allclose(read_cloud(path), pts, rtol=1e-6, atol=1e-7)
    mesh = trimesh.creation.box()  # vertices then faces (list property)
    path = tmp_path / "box.ply"
    path.write_bytes(mesh.export(file_type="ply"))
    got = read_cloud(path)
    np.testing.assert_allclose(np.sort(got, axis=0), np.sort(mesh.vertices, axis=0).astype(np.float32))
    for binary in (False, True):
        write_cloud(tmp_path / "ours.ply", pts, binary=binary)
        loaded = trimesh.load(tmp_path / "ours.ply")
        np.testing.assert_array_equal(np.asarray(loaded.vertices, dtype=np.float32), pts)


def test_ply_handwritten_layouts(tmp_path):
    pts = _cloud(8, 6)
    # big endian, doubles, a face element (with list) before the vertices, extra property
    faces = b"".join(struct.pack(">B3i", 3, 0, 1, 2) for _ in range(2))
    verts = b"".join(struct.pack(">ddBd", *p[:2].astype(np.float64), 7, p[2]) for p in pts)
    head = (
        "ply\nformat binary_big_endian 1.0\ncomment hand made\nelement face 2\n"
        "property list uchar int vertex_indices\nelement vertex 6\nproperty double x\n"
        "property double y\nproperty uchar flag\nproperty double z\nend_header\n"
    )
    np.testing.assert_array_equal(read_cloud(_write(tmp_path / "be.ply", head.encode() + faces + verts)), pts)
    ascii_text = (
        "ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\n"
        "element vertex 2\nproperty float z\nproperty float y\nproperty float x\nend_header\n"
        "3 0 1 1\n1 2 3\n\n4 5 6\n"
    )
    np.testing.assert_array_equal(read_cloud(_write(tmp_path / "a.ply", ascii_text)), [[3, 2, 1], [6, 5, 4]])


def test_ply_errors(tmp_path):
    base = (
        "ply\nformat ascii 1.0\nelement vertex 2\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    for body, line, needle in [
        (base + "1 2 3\n1 q 3\n", 9, "'q'"),
        (base + "1 2 3\n1 2\n", 9, "expected 3"),
        (base + "1 2 3\n", None, "ends after 1 of 2"),
        (base + "1 2 3\n1 inf 3\n", 9, "NaN"),
        (base.replace("property float z\n", ""), 3, "'z'"),
        (base.replace("format ascii 1.0\n", ""), None, "no format"),
        (base.replace("end_header\n", ""), None, "end_header"),
        (base.replace("ply\n", "plx\n"), 1, "not a PLY"),
        (base.replace("property float y", "property quad y"), 5, "bad property"),
        (base.replace("element vertex 2", "element face 2"), None, "no 'vertex'"),
        (base.replace("element vertex 2", "element vertex 0") , None, "empty"),
    ]:
        with pytest.raises(DataFormatError, match=re.escape(needle)) as info:
            read_cloud(_write(tmp_path / "bad.ply", body))
        assert needle in info.value.reason, (body, info.value)
        if line is not None:
            assert info.value.line == line, (body, info.value)
    binary = base.replace("ascii", "binary_little_endian").encode() + np.zeros(5, "<f4").tobytes()
    with pytest.raises(DataFormatError, match="truncated"):
        read_cloud(_write(tmp_path / "bin.ply", binary))


def test_cloud_io_generic_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.ply"):
        read_cloud(tmp_path / "missing.ply")
    with pytest.raises(DataFormatError, match="unknown point-cloud extension '.obj'"):
        read_cloud(_write(tmp_path / "m.obj", "v 0 0 0\n"))
    with pytest.raises(DataFormatError, match="unknown point-cloud extension"):
        write_cloud(tmp_path / "m.stl", _cloud())
    with pytest.raises(DataFormatError, match="empty"):
        read_cloud(_write(tmp_path / "e.pcd", HEADER.format(n=0, data="ascii")))
    for bad in (np.zeros((0, 3)), np.zeros((4, 4)), [[0.0, np.inf, 0.0]], "text"):
        with pytest.raises(DataFormatError, match="w.npy"):
            write_cloud(tmp_path / "w.npy", bad)
    (tmp_path / "dir.xyz").mkdir()
    with pytest.raises(DataFormatError, match="not a regular file"):
        read_cloud(tmp_path / "dir.xyz")


# ----------------------------------------------------------------------------------------------
# properties



@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    """A folder reused across hypothesis examples (function-scoped tmp_path is not)."""
    return tmp_path_factory.mktemp("cloud-io-properties")

_FINITE32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
_CLOUDS = st.integers(1, 40).flatmap(lambda n: arrays(np.float32, (n, 3), elements=_FINITE32))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pts=_CLOUDS, case=st.sampled_from(CASES))
def test_property_round_trip_exact(scratch, pts, case):
    ext, binary = case
    path = scratch / f"prop{ext}"
    write_cloud(path, pts, binary=binary)
    back = read_cloud(path)
    np.testing.assert_array_equal(back, pts)


@settings(max_examples=40, deadline=None)
@given(pts=st.integers(1, 40).flatmap(
    lambda n: arrays(np.float32, (n, 3), elements=st.floats(-1000, 1000, width=32))
))
def test_property_six_decimal_pcd_error_bound(scratch, pts):
    path = scratch / "six.pcd"
    write_pcd(path, pts)  # KeypointNet's 6 decimals
    back = read_pcd(path)
    err = np.abs(back.astype(np.float64) - pts.astype(np.float64))
    # 0.5e-6 from the rounding plus half a float32 ulp when reading back
    assert np.all(err <= 5e-7 + np.abs(pts) * 6e-8 + 1e-12)


_PREFIXES = {
    ".pcd": [b"", HEADER.format(n=3, data="ascii").encode(), HEADER.format(n=3, data="binary").encode(),
             HEADER.format(n=3, data="binary_compressed").encode()],
    ".ply": [b"", b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
             b"property float z\nend_header\n",
             b"ply\nformat binary_little_endian 1.0\nelement face 1\nproperty list uchar int i\n"
             b"element vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"],
    ".npy": [b"", b"\x93NUMPY\x01\x00v\x00{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }"
             + b" " * 60 + b"\n"],
    ".xyz": [b"", b"1 2 3\n"],
    ".txt": [b""],
}


@settings(max_examples=250, deadline=None)
@given(
    ext=st.sampled_from(sorted(_PREFIXES)),
    pick=st.integers(0, 3),
    tail=st.binary(max_size=300) | st.text(alphabet="0123456789 .-e\n#,nafi", max_size=200).map(str.encode),
)
def test_property_garbage_raises_only_data_format_error(scratch, ext, pick, tail):
    prefixes = _PREFIXES[ext]
    path = scratch / f"garbage{ext}"
    path.write_bytes(prefixes[pick % len(prefixes)] + tail)
    try:
        out = read_cloud(path)
    except DataFormatError as exc:
        assert str(path) in str(exc)
        return
    # garbage that happens to be a valid cloud must still honour the contract
    assert out.dtype == np.float32 and out.ndim == 2 and out.shape[1] == 3 and out.shape[0] >= 1
    assert np.isfinite(out).all()

