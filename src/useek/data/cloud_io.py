"""Read and write bare point clouds in the common file formats, chosen by extension.

=========== ===================================================================================
extension   format
=========== ===================================================================================
``.pcd``    PCD (ascii, binary, binary_compressed), :mod:`useek.data.pcd`
``.ply``    PLY (ascii, binary little/big endian): the ``x y z`` of the ``vertex`` element;
            faces and other properties are ignored (a mesh gives its vertices, not a sampling)
``.npy``    numpy array (N, 3) or (N, >= 3) (first three columns); pickles are refused
``.xyz``    text, one point a line, whitespace- or comma-separated, first three columns used,
``.txt``    ``#`` starts a comment
=========== ===================================================================================

Every reader returns a float32 (N, 3) array with N >= 1 and finite values; anything else raises
:class:`~useek.data.errors.DataFormatError` naming the file (and line for text formats).
Writers are atomic and exact: reading a written file gives back the same float32 values.
"""

from __future__ import annotations

import io
import os
import re
import struct
import warnings
from pathlib import Path

import numpy as np

from useek.data.errors import DataFormatError
from useek.data.pcd import atomic_write_bytes, checked_points, format_float32, read_pcd, write_pcd

__all__ = ["CLOUD_EXTENSIONS", "read_cloud", "write_cloud"]

CLOUD_EXTENSIONS: tuple[str, ...] = (".pcd", ".ply", ".npy", ".xyz", ".txt")
_TEXT_SPLIT = re.compile(r"\s*,\s*|\s+")


def _extension(path: Path) -> str:
    ext = path.suffix.lower()
    if ext not in CLOUD_EXTENSIONS:
        raise DataFormatError(
            f"unknown point-cloud extension {ext or '(none)'!r}; supported: {', '.join(CLOUD_EXTENSIONS)}", path
        )
    return ext


def read_cloud(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a point cloud file; the format follows the extension (see the module table).

    Returns:
        float32 array (N, 3), N >= 1, finite.

    Raises:
        FileNotFoundError: no such file.
        DataFormatError: unknown extension, malformed content, empty cloud, NaN/inf
            coordinates, wrong array shape or dtype.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    ext = _extension(path)
    if not path.is_file():
        raise DataFormatError("not a regular file", path)
    try:
        if ext == ".pcd":
            xyz = read_pcd(path)
        elif ext == ".ply":
            xyz = _read_ply(path)
        elif ext == ".npy":
            xyz = _read_npy(path)
        else:
            xyz = _read_text(path)
    except DataFormatError:
        raise
    except (ValueError, OverflowError, MemoryError, struct.error, EOFError, UnicodeError) as exc:
        raise DataFormatError(f"cannot read {ext} file: {exc}", path) from None
    return _final(xyz, path)


def _final(xyz: np.ndarray, path: Path, row_to_line=None) -> np.ndarray:
    xyz = np.asarray(xyz)
    if xyz.ndim != 2 or xyz.shape[1] != 3:  # pragma: no cover - readers guarantee it
        raise DataFormatError(f"expected (N, 3) coordinates, got shape {xyz.shape}", path)
    if xyz.shape[0] == 0:
        raise DataFormatError("the cloud is empty (0 points)", path)
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.ascontiguousarray(xyz, dtype=np.float32)
    bad = ~np.isfinite(out).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        line = None if row_to_line is None else row_to_line(first)
        raise DataFormatError(
            f"{int(bad.sum())} point(s) have NaN, infinite or out-of-float32-range coordinates "
            f"(first: point {first})",
            path,
            line,
        )
    return out


# ----------------------------------------------------------------------------------------------
# PLY

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


class _PlyElement:
    def __init__(self, name: str, count: int, line: int) -> None:
        self.name = name
        self.count = count
        self.line = line
        # (name, code) for scalars, (name, (count_code, item_code)) for lists
        self.props: list[tuple[str, object]] = []

    @property
    def has_lists(self) -> bool:
        return any(isinstance(code, tuple) for _, code in self.props)


def _read_ply(path: Path) -> np.ndarray:
    buf = path.read_bytes()
    pos, lineno = 0, 0
    fmt: str | None = None
    elements: list[_PlyElement] = []
    while True:
        if pos >= len(buf):
            raise DataFormatError("header has no end_header line", path, max(lineno, 1))
        nl = buf.find(b"\n", pos)
        end = len(buf) if nl < 0 else nl
        raw, pos = buf[pos:end], end + 1
        lineno += 1
        try:
            text = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise DataFormatError("header line is not ASCII text (not a PLY file?)", path, lineno) from None
        if lineno == 1:
            if text != "ply":
                raise DataFormatError("not a PLY file (first line is not 'ply')", path, 1)
            continue
        tokens = text.split()
        if not tokens or tokens[0] in ("comment", "obj_info"):
            continue
        key = tokens[0]
        if key == "end_header":
            break
        if key == "format":
            if fmt is not None or len(tokens) != 3 or tokens[1] not in _PLY_FORMATS:
                raise DataFormatError(f"bad format line {text[:60]!r}", path, lineno)
            fmt = tokens[1]
        elif key == "element":
            if len(tokens) != 3 or not tokens[2].isdigit():
                raise DataFormatError(f"bad element line {text[:60]!r}", path, lineno)
            elements.append(_PlyElement(tokens[1], int(tokens[2]), lineno))
        elif key == "property":
            if not elements:
                raise DataFormatError("property before any element", path, lineno)
            if len(tokens) == 5 and tokens[1] == "list":
                if tokens[2] not in _PLY_TYPES or tokens[3] not in _PLY_TYPES:
                    raise DataFormatError(f"unknown list types in {text[:60]!r}", path, lineno)
                elements[-1].props.append((tokens[4], (_PLY_TYPES[tokens[2]], _PLY_TYPES[tokens[3]])))
            elif len(tokens) == 3 and tokens[1] in _PLY_TYPES:
                elements[-1].props.append((tokens[2], _PLY_TYPES[tokens[1]]))
            else:
                raise DataFormatError(f"bad property line {text[:60]!r}", path, lineno)
        else:
            raise DataFormatError(f"unknown header keyword {key[:40]!r}", path, lineno)
    if fmt is None:
        raise DataFormatError("header has no format line", path, lineno)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None:
        raise DataFormatError("no 'vertex' element", path, lineno)
    names = [n for n, _ in vertex.props]
    for axis in ("x", "y", "z"):
        if names.count(axis) != 1:
            raise DataFormatError(f"vertex element needs exactly one {axis!r} property", path, vertex.line)
        if isinstance(vertex.props[names.index(axis)][1], tuple):
            raise DataFormatError(f"vertex property {axis!r} is a list", path, vertex.line)
    if vertex.has_lists:
        raise DataFormatError("vertex elements with list properties are not supported", path, vertex.line)
    cols = [names.index(a) for a in ("x", "y", "z")]
    if fmt == "ascii":
        return _read_ply_ascii(buf[pos:], elements, vertex, cols, path, lineno + 1)
    return _read_ply_binary(buf, pos, elements, vertex, cols, _PLY_FORMATS[fmt], path)


def _read_ply_binary(
    buf: bytes,
    offset: int,
    elements: list[_PlyElement],
    vertex: _PlyElement,
    cols: list[int],
    endian: str,
    path: Path,
) -> np.ndarray:
    for el in elements:
        if el is vertex:
            dtype = np.dtype([(f"p{i}", endian + code) for i, (_, code) in enumerate(el.props)])
            need = el.count * dtype.itemsize
            if len(buf) - offset < need:
                raise DataFormatError(
                    f"binary vertex data truncated: {el.count} vertices need {need} bytes, "
                    f"{max(len(buf) - offset, 0)} left",
                    path,
                )
            rec = np.frombuffer(buf, dtype=dtype, count=el.count, offset=offset)
            if el.count == 0:
                return np.empty((0, 3))
            with np.errstate(invalid="ignore"):  # signalling NaNs are reported by _final
                return np.stack([rec[f"p{c}"].astype(np.float64) for c in cols], axis=1)
        if not el.has_lists:
            offset += el.count * sum(np.dtype(code).itemsize for _, code in el.props)
        else:  # walk the records one by one (each takes at least one byte)
            for _ in range(el.count):
                for _, code in el.props:
                    if isinstance(code, tuple):
                        ctype = np.dtype(endian + code[0])
                        if offset + ctype.itemsize > len(buf):
                            offset = len(buf) + 1
                            break
                        n = int(np.frombuffer(buf, dtype=ctype, count=1, offset=offset)[0])
                        if n < 0:
                            raise DataFormatError(f"negative list length in element {el.name!r}", path)
                        offset += ctype.itemsize + n * np.dtype(code[1]).itemsize
                    else:
                        offset += np.dtype(code).itemsize
                if offset > len(buf):
                    break
        if offset > len(buf):
            raise DataFormatError(f"binary data truncated in element {el.name!r} before the vertices", path)
    raise AssertionError("unreachable")  # pragma: no cover


def _read_ply_ascii(
    data: bytes, elements: list[_PlyElement], vertex: _PlyElement, cols: list[int], path: Path, first_line: int
) -> np.ndarray:
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        line = first_line + data[: exc.start].count(b"\n")
        raise DataFormatError("non-ASCII byte in ascii data", path, line) from None
    lines = text.split("\n")
    nonblank = [i for i, ln in enumerate(lines) if ln.strip()]
    start = 0
    for el in elements:
        if el is vertex:
            break
        start += el.count
    rows = nonblank[start : start + vertex.count]
    if len(rows) < vertex.count:
        raise DataFormatError(
            f"ascii data ends after {len(rows)} of {vertex.count} vertices", path, first_line + len(lines) - 1
        )
    if vertex.count == 0:
        return np.empty((0, 3))
    block = [lines[i] for i in rows]
    nprops = len(vertex.props)
    try:
        values = np.loadtxt(block, dtype=np.float64, comments=None, ndmin=2)
        if values.shape[1] != nprops:
            raise ValueError("wrong column count")
    except ValueError:
        for i in rows:
            toks = lines[i].split()
            if len(toks) != nprops:
                reason = f"expected {nprops} vertex values, got {len(toks)}"
                raise DataFormatError(reason, path, first_line + i) from None
            for tok in toks:
                if not _is_float(tok):
                    raise DataFormatError(f"non-numeric value {tok[:40]!r}", path, first_line + i) from None
        raise DataFormatError("cannot parse the ascii vertex data", path, first_line + rows[0]) from None
    xyz = values[:, cols]
    with np.errstate(over="ignore", invalid="ignore"):
        bad = ~np.isfinite(xyz.astype(np.float32)).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        line = first_line + rows[first]
        raise DataFormatError("NaN, infinite or out-of-float32-range coordinates", path, line)
    return xyz


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return "_" not in token


# ----------------------------------------------------------------------------------------------
# NPY


def _read_npy(path: Path) -> np.ndarray:
    size = path.stat().st_size
    with open(path, "rb") as fh:
        try:
            with warnings.catch_warnings():  # numpy warns about odd (Python 2 style) headers
                warnings.simplefilter("ignore")
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                else:
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        except Exception as exc:  # numpy raises ValueError, but be safe with garbage
            raise DataFormatError(f"not a valid .npy file ({exc})", path) from None
        header_end = fh.tell()
    if dtype.hasobject:
        raise DataFormatError("holds Python objects (pickles are refused)", path)
    if dtype.fields is not None or dtype.subdtype is not None or not (
        np.issubdtype(dtype, np.integer) or np.issubdtype(dtype, np.floating)
    ):
        raise DataFormatError(f"expected a numeric array, got dtype {dtype}", path)
    if len(shape) != 2 or shape[1] < 3:
        raise DataFormatError(f"expected an array of shape (N, 3) or (N, >=3), got {tuple(shape)}", path)
    need = int(shape[0]) * int(shape[1]) * dtype.itemsize
    if size - header_end < need:
        reason = f"truncated: shape {tuple(shape)} needs {need} data bytes, found {size - header_end}"
        raise DataFormatError(reason, path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            arr = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise DataFormatError(f"cannot load ({exc})", path) from None
    with np.errstate(invalid="ignore"):
        return np.asarray(arr[:, :3], dtype=np.float64)


# ----------------------------------------------------------------------------------------------
# XYZ / TXT


def _read_text(path: Path) -> np.ndarray:
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError("not UTF-8 text", path, raw[: exc.start].count(b"\n") + 1) from None
    rows: list[tuple[float, float, float]] = []
    lines: list[int] = []
    for lineno, line in enumerate(text.split("\n"), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        toks = _TEXT_SPLIT.split(body)
        if len(toks) < 3:
            raise DataFormatError(f"expected at least 3 values (x y z), got {len(toks)}", path, lineno)
        try:
            if "_" in toks[0] or "_" in toks[1] or "_" in toks[2]:
                raise ValueError
            rows.append((float(toks[0]), float(toks[1]), float(toks[2])))
        except ValueError:
            bad = next(t for t in toks[:3] if not _is_float(t))
            raise DataFormatError(f"non-numeric value {bad[:40]!r}", path, lineno) from None
        lines.append(lineno)
    xyz = np.array(rows, dtype=np.float64).reshape(-1, 3)
    with np.errstate(over="ignore", invalid="ignore"):
        bad = ~np.isfinite(xyz.astype(np.float32)).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise DataFormatError("NaN, infinite or out-of-float32-range coordinates", path, lines[first])
    return xyz


# ----------------------------------------------------------------------------------------------
# writing


def write_cloud(path: str | os.PathLike[str], points: object, *, binary: bool = False) -> None:
    """Write ``points`` (N >= 1, finite) in the format given by the extension, atomically.

    ``binary`` selects ``DATA binary`` for ``.pcd`` and ``binary_little_endian`` for ``.ply``
    (ascii otherwise); ``.npy`` is always binary and ``.xyz``/``.txt`` always text. Values are
    stored as float32, and text output uses the shortest decimals that read back exactly.

    Raises:
        DataFormatError: unknown extension, empty cloud, wrong shape, NaN/inf values.
        ValueError: ``binary=True`` for a text-only format.
    """
    path = Path(path)
    ext = _extension(path)
    pts = checked_points(points, path, min_points=1)
    if ext == ".pcd":
        write_pcd(path, pts, binary=binary, precision=None)
    elif ext == ".ply":
        n = pts.shape[0]
        fmt = "binary_little_endian" if binary else "ascii"
        header = (
            f"ply\nformat {fmt} 1.0\ncomment written by useek\nelement vertex {n}\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n"
        ).encode("ascii")
        if binary:
            body = pts.astype("<f4").tobytes()
        else:
            body = "".join(f"{a} {b} {c}\n" for a, b, c in format_float32(pts).tolist()).encode("ascii")
        atomic_write_bytes(path, header + body)
    elif ext == ".npy":
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(pts, dtype=np.float32), allow_pickle=False)
        atomic_write_bytes(path, buf.getvalue())
    else:
        if binary:
            raise ValueError(f"{path}: {ext} is a text format; binary=True is not available")
        body = "".join(f"{a} {b} {c}\n" for a, b, c in format_float32(pts).tolist())
        atomic_write_bytes(path, body.encode("ascii"))
