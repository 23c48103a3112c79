"""Read and write bare point clouds in the common file formats, chosen by extension.

=========== ===================================================================================
extension   format
=========== ===================================================================================
``.pcd``    PCD (ascii, binary; binary_compressed with ``pypcd4``), :mod:`useek.data.pcd`
``.ply``    PLY (ascii, binary little/big endian): the ``x y z`` of the ``vertex`` element;
            faces and other properties are ignored (a mesh gives its vertices, not a sampling)
``.off``    OFF mesh (through trimesh): its vertices; written as vertices without faces
``.npy``    numpy array (N, 3) or (N, >= 3) (first three columns); pickles are refused
``.xyz``    text, one point a line, whitespace- or comma-separated, first three columns used,
``.txt``    ``#`` starts a comment
=========== ===================================================================================

Every reader returns a float32 (N, 3) array with N >= 1 and finite values; anything else raises
:class:`~useek.io.DataFormatError` naming the file (and line for text formats and headers).
Binary PLY bodies and OFF files are decoded by trimesh; headers and text rows are parsed here,
so that an error can name its line. Writers are atomic and exact: reading a written file gives
back the same float32 values.
"""

from __future__ import annotations

import io
import os
import re
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from useek.data.pcd import read_pcd, write_pcd
from useek.data.tables import checked_points, data_rows, finite_cloud, format_float32, header_lines, parse_rows
from useek.io import DataFormatError, atomic_write_bytes, read_text

__all__ = ["CLOUD_EXTENSIONS", "read_cloud", "write_cloud"]

CLOUD_EXTENSIONS: tuple[str, ...] = (".pcd", ".ply", ".off", ".npy", ".xyz", ".txt")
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
    readers = {".pcd": read_pcd, ".ply": _read_ply, ".off": _read_off, ".npy": _read_npy}
    try:
        xyz = readers.get(ext, _read_text)(path)
    except DataFormatError:
        raise
    except (ValueError, OverflowError, MemoryError, struct.error, EOFError, UnicodeError) as exc:
        raise DataFormatError(f"cannot read {ext} file: {exc}", path) from None
    if len(xyz) == 0:
        raise DataFormatError("the cloud is empty (0 points)", path)
    return xyz


def _read_off(path: Path) -> np.ndarray:
    return finite_cloud(_trimesh_vertices(path.read_bytes(), "off", path), path)


# ----------------------------------------------------------------------------------------------
# PLY: the header is checked here (located errors), ascii vertices are parsed by the shared row
# reader (located errors), binary bodies are decoded by trimesh.

_PLY_TYPES = {
    "char", "int8", "uchar", "uint8", "short", "int16", "ushort", "uint16",
    "int", "int32", "uint", "uint32", "float", "float32", "double", "float64",
}  # fmt: skip
_PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")


@dataclass
class _PlyElement:
    name: str
    count: int
    line: int
    props: list[tuple[str, bool]] = field(default_factory=list)  # (name, is a list)


def _ply_header(buf: bytes, path: Path) -> tuple[str, list[_PlyElement], int, int]:
    """(format, elements, line number and byte offset after ``end_header``)."""
    fmt: str | None = None
    elements: list[_PlyElement] = []
    lineno = offset = 0
    for lineno, text, offset in header_lines(buf, path, "PLY"):
        tokens = text.split()
        if lineno == 1:
            if text != "ply":
                raise DataFormatError("not a PLY file (first line is not 'ply')", path, 1)
        elif not tokens or tokens[0] in ("comment", "obj_info"):
            continue
        elif tokens[0] == "end_header":
            break
        elif tokens[0] == "format":
            if fmt is not None or len(tokens) != 3 or tokens[1] not in _PLY_FORMATS:
                raise DataFormatError(f"bad format line {text[:60]!r}", path, lineno)
            fmt = tokens[1]
        elif tokens[0] == "element":
            if len(tokens) != 3 or not tokens[2].isdigit():
                raise DataFormatError(f"bad element line {text[:60]!r}", path, lineno)
            elements.append(_PlyElement(tokens[1], int(tokens[2]), lineno))
        elif tokens[0] == "property":
            if not elements:
                raise DataFormatError("property before any element", path, lineno)
            if len(tokens) == 5 and tokens[1] == "list":
                if tokens[2] not in _PLY_TYPES or tokens[3] not in _PLY_TYPES:
                    raise DataFormatError(f"unknown list types in {text[:60]!r}", path, lineno)
                elements[-1].props.append((tokens[4], True))
            elif len(tokens) == 3 and tokens[1] in _PLY_TYPES:
                elements[-1].props.append((tokens[2], False))
            else:
                raise DataFormatError(f"bad property line {text[:60]!r}", path, lineno)
        else:
            raise DataFormatError(f"unknown header keyword {tokens[0][:40]!r}", path, lineno)
    else:
        raise DataFormatError("header has no end_header line", path, max(lineno, 1))
    if fmt is None:
        raise DataFormatError("header has no format line", path, lineno)
    return fmt, elements, lineno, offset


def _read_ply(path: Path) -> np.ndarray:
    buf = path.read_bytes()
    fmt, elements, lineno, offset = _ply_header(buf, path)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None:
        raise DataFormatError("no 'vertex' element", path, lineno)
    names = [name for name, _ in vertex.props]
    for axis in ("x", "y", "z"):
        if names.count(axis) != 1:
            raise DataFormatError(f"vertex element needs exactly one {axis!r} property", path, vertex.line)
        if vertex.props[names.index(axis)][1]:
            raise DataFormatError(f"vertex property {axis!r} is a list", path, vertex.line)
    if any(is_list for _, is_list in vertex.props):
        raise DataFormatError("vertex elements with list properties are not supported", path, vertex.line)
    if vertex.count == 0:
        return np.empty((0, 3))
    if fmt != "ascii":
        return finite_cloud(_trimesh_vertices(buf, "ply", path, vertex.count), path)
    numbers, lines, last = data_rows(buf[offset:], lineno + 1, path)
    start = sum(e.count for e in elements[: elements.index(vertex)])  # one line per record
    numbers, lines = numbers[start : start + vertex.count], lines[start : start + vertex.count]
    if len(lines) < vertex.count:
        raise DataFormatError(f"ascii data ends after {len(lines)} of {vertex.count} vertices", path, last)
    values = parse_rows(lines, numbers, len(names), path, "vertex values")
    return finite_cloud(values[:, [names.index(a) for a in ("x", "y", "z")]], path, numbers)


def _trimesh_vertices(buf: bytes, file_type: str, path: Path, count: int | None = None) -> np.ndarray:
    """The vertices of a mesh or point-cloud file, decoded by trimesh (in file order)."""
    import trimesh

    try:
        loaded = trimesh.load(io.BytesIO(buf), file_type=file_type, process=False)
        vertices = np.asarray(loaded.vertices, dtype=np.float64).reshape(-1, 3)
    except Exception as exc:  # trimesh raises assorted types on malformed files
        detail = "truncated or corrupt data" if file_type == "ply" else "not readable"
        raise DataFormatError(f"{detail} ({type(exc).__name__}: {exc})", path) from None
    if count is not None and len(vertices) != count:
        raise DataFormatError(f"trimesh read {len(vertices)} of the {count} vertices", path)
    return vertices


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
        return finite_cloud(np.asarray(arr[:, :3], dtype=np.float64), path)


# ----------------------------------------------------------------------------------------------
# XYZ / TXT


def _read_text(path: Path) -> np.ndarray:
    numbers, lines = [], []
    for number, line in enumerate(read_text(path).split("\n"), start=1):
        body = line.split("#", 1)[0].strip()
        if body:
            numbers.append(number)
            lines.append(body)
    xyz = parse_rows(lines, numbers, 3, path, "values (x y z)", exact=False, split=_TEXT_SPLIT.split)
    return finite_cloud(xyz, path, numbers)


# ----------------------------------------------------------------------------------------------
# writing


def write_cloud(path: str | os.PathLike[str], points: object, *, binary: bool = False) -> None:
    """Write ``points`` (N >= 1, finite) in the format given by the extension, atomically.

    ``binary`` selects ``DATA binary`` for ``.pcd`` and ``binary_little_endian`` for ``.ply``
    (ascii otherwise); ``.npy`` is always binary and ``.off``/``.xyz``/``.txt`` always text.
    Values are stored as float32, and text output uses the shortest decimals that read back
    exactly.

    Raises:
        DataFormatError: unknown extension, empty cloud, wrong shape, NaN/inf values.
        ValueError: ``binary=True`` for a text-only format.
    """
    path = Path(path)
    ext = _extension(path)
    pts = checked_points(points, path, min_points=1)
    if binary and ext in (".off", ".xyz", ".txt"):
        raise ValueError(f"{path}: {ext} is a text format; binary=True is not available")
    if ext == ".pcd":
        write_pcd(path, pts, binary=binary, precision=None)
        return
    rows = "".join(f"{a} {b} {c}\n" for a, b, c in format_float32(pts).tolist())
    if ext == ".npy":
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(pts, dtype=np.float32), allow_pickle=False)
        data = buf.getvalue()
    elif ext == ".ply":
        header = (
            f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\ncomment written by useek\n"
            f"element vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
        ).encode("ascii")
        data = header + (pts.astype("<f4").tobytes() if binary else rows.encode("ascii"))
    else:
        data = (f"OFF\n{len(pts)} 0 0\n" + rows if ext == ".off" else rows).encode("ascii")
    atomic_write_bytes(path, data)
