"""Point Cloud Data (``.pcd``) reader and writer, written for this project.

Only what the project needs: the ``x y z`` coordinates of unorganised or organised clouds stored
as ``DATA ascii`` or ``DATA binary`` (KeypointNet's encodings, read here), little-endian.
``DATA binary_compressed`` (LZF, as PCL and Open3D write it) is decoded by the optional package
``pypcd4`` (``pip install 'useek[pcd]'``); without it such a file raises a clear error. Every other
field (``rgb``, normals, intensity, ...) is parsed for layout and then ignored.

The writer produces the layout of KeypointNet's official clouds::

    VERSION .7
    FIELDS x y z rgb
    SIZE 4 4 4 4
    TYPE F F F U
    COUNT 1 1 1 1
    WIDTH 2048
    HEIGHT 1
    VIEWPOINT 0 0 0 1 0 0 0
    POINTS 2048
    DATA ascii
    0.000516 0.090109 0.312657 16777215

Any malformed file raises :class:`~useek.data.errors.DataFormatError` naming the file and, where a
line is to blame (header lines and ascii data), its 1-based line number.
"""

from __future__ import annotations

import io
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import numpy as np

from useek.data.tables import checked_points, data_rows, finite_cloud, format_float32, header_lines, parse_rows
from useek.io import DataFormatError, atomic_write_bytes

__all__ = ["PcdHeader", "read_pcd", "read_pcd_header", "write_pcd"]

_KEYWORDS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
_REQUIRED = ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "POINTS", "DATA")
_VALID_SIZES = {"F": (4, 8), "U": (1, 2, 4, 8), "I": (1, 2, 4, 8)}
_DATA_KINDS = ("ascii", "binary", "binary_compressed")
_WHITESPACE = b" \t\r\n"


@dataclass(frozen=True)
class PcdHeader:
    """The parsed header of a PCD file.

    Attributes:
        fields, sizes, types, counts: per-field layout (``TYPE`` letters are ``F``, ``U``, ``I``).
        width, height, points: cloud dimensions (``points == width * height``).
        viewpoint: the 7 ``VIEWPOINT`` numbers (translation + quaternion w x y z); not applied.
        data: ``"ascii"``, ``"binary"`` or ``"binary_compressed"``.
        data_offset: byte offset of the first data byte.
        data_line: 1-based line number of the first data line (meaningful for ascii data).
    """

    fields: tuple[str, ...]
    sizes: tuple[int, ...]
    types: tuple[str, ...]
    counts: tuple[int, ...]
    width: int
    height: int
    viewpoint: tuple[float, ...]
    points: int
    data: str
    data_offset: int
    data_line: int

    def column_of(self, field: str) -> int:
        """Index of ``field``'s first value among the values of one point."""
        i = self.fields.index(field)
        return int(sum(self.counts[:i]))

    @property
    def values_per_point(self) -> int:
        return int(sum(self.counts))

    def record_dtype(self) -> np.dtype:
        """Little-endian numpy dtype of one binary point record (fields named ``f0``, ``f1``...)."""
        parts = []
        for i, (size, kind, count) in enumerate(zip(self.sizes, self.types, self.counts)):
            fmt = np.dtype(f"<{ {'F': 'f', 'U': 'u', 'I': 'i'}[kind]}{size}")
            parts.append((f"f{i}", fmt) if count == 1 else (f"f{i}", fmt, (count,)))
        return np.dtype(parts)


# ----------------------------------------------------------------------------------------------
# reading


def read_pcd_header(path: str | os.PathLike[str]) -> PcdHeader:
    """Parse and check the header of the PCD file at ``path``."""
    path = Path(path)
    return _parse_header(_read_bytes(path), path)


def read_pcd(path: str | os.PathLike[str]) -> np.ndarray:
    """Read the ``x y z`` coordinates of a PCD file.

    Returns:
        float32 array (N, 3), N = ``POINTS`` (0 for an empty but well-formed file).

    Raises:
        FileNotFoundError: no such file.
        DataFormatError: malformed header (missing or duplicated keyword, inconsistent SIZE/TYPE/
            COUNT, ``POINTS != WIDTH * HEIGHT``), no x/y/z fields, non-numeric ascii values, a
            wrong number of values or points, truncated binary data, NaN or infinite coordinates;
            ``binary_compressed`` data without the optional package ``pypcd4``, or corrupt.
    """
    path = Path(path)
    buf = _read_bytes(path)
    try:
        header = _parse_header(buf, path)
        if header.data == "ascii":
            return _read_ascii(buf, header, path)
        if header.data == "binary":
            return _read_binary(buf, header, path)
        return _read_binary_compressed(buf, header, path)
    except DataFormatError:
        raise
    except (ValueError, OverflowError, MemoryError, struct.error) as exc:  # safety net for garbage
        raise DataFormatError(f"cannot parse PCD data: {exc}", path) from None


def _read_bytes(path: Path) -> bytes:
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if not path.is_file():
        raise DataFormatError("not a regular file", path)
    return path.read_bytes()


def _parse_header(buf: bytes, path: Path) -> PcdHeader:
    values: dict[str, list[str]] = {}
    lines: dict[str, int] = {}
    lineno, data_offset = 0, 0
    for lineno, text, data_offset in header_lines(buf, path, "PCD"):
        if not text or text.startswith("#"):
            continue
        key, *rest = text.split()
        if key not in _KEYWORDS:
            raise DataFormatError(f"unknown header keyword {key[:40]!r} (not a PCD file?)", path, lineno)
        if key in values:
            raise DataFormatError(f"header keyword {key} appears twice", path, lineno)
        values[key], lines[key] = rest, lineno
        if key == "DATA":
            break
    missing = [k for k in _REQUIRED if k not in values]
    if "DATA" not in values:
        raise DataFormatError(f"header ends without {', '.join(missing)} (not a PCD file?)", path, max(lineno, 1))

    def fail(reason: str, key: str) -> NoReturn:
        raise DataFormatError(reason, path, lines.get(key))

    if missing:
        fail(f"header lacks {', '.join(missing)}", "DATA")
    fields = tuple(values["FIELDS"])
    if not fields:
        fail("FIELDS lists no field", "FIELDS")

    def per_field(key: str, convert: type, default: list[str] | None = None) -> tuple:
        toks = values.get(key, default)
        if toks is None or len(toks) != len(fields):
            fail(f"{key} has {0 if toks is None else len(toks)} entries but FIELDS has {len(fields)}", key)
        try:
            return tuple(convert(t) for t in toks)
        except ValueError:
            fail(f"{key} entries must be integers", key)

    sizes, types, counts = per_field("SIZE", int), per_field("TYPE", str.upper), per_field("COUNT", int, ["1"] * len(fields))
    for name, size, kind, count in zip(fields, sizes, types, counts):
        if kind not in _VALID_SIZES:
            fail(f"field {name!r} has unknown TYPE {kind!r}", "TYPE")
        if size not in _VALID_SIZES[kind]:
            fail(f"field {name!r}: SIZE {size} is invalid for TYPE {kind}", "SIZE")
        if count < 1:
            fail(f"field {name!r}: COUNT must be >= 1, got {count}", "COUNT")

    def integer(key: str) -> int:
        toks = values[key]
        if len(toks) != 1:
            fail(f"{key} needs exactly one integer, got {' '.join(toks)!r}", key)
        if not toks[0].isdigit():  # int() would take "+1", "1_0" and " 1"
            fail(f"{key} is not a non-negative integer: {toks[0]!r}", key)
        return int(toks[0])

    width, height, points = integer("WIDTH"), integer("HEIGHT"), integer("POINTS")
    if width * height != points:
        fail(f"POINTS {points} does not match WIDTH x HEIGHT = {width} x {height}", "POINTS")
    viewpoint: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    if "VIEWPOINT" in values:
        try:
            viewpoint = tuple(float(t) for t in values["VIEWPOINT"])
        except ValueError:
            viewpoint = ()
        if len(viewpoint) != 7:
            fail("VIEWPOINT needs 7 numbers", "VIEWPOINT")
    data = " ".join(values["DATA"]).lower()
    if data not in _DATA_KINDS:
        fail(f"DATA must be one of {', '.join(_DATA_KINDS)}, got {' '.join(values['DATA'])[:40]!r}", "DATA")
    for axis in ("x", "y", "z"):
        hits = [i for i, f in enumerate(fields) if f == axis]
        if len(hits) != 1:
            what = "no" if not hits else "more than one"
            fail(f"{what} {axis!r} field (FIELDS {' '.join(fields)}); x, y and z are required", "FIELDS")
        if counts[hits[0]] != 1:
            fail(f"field {axis!r} must have COUNT 1", "COUNT")
    return PcdHeader(fields, sizes, types, counts, width, height, viewpoint, points, data, data_offset, lineno + 1)


def _read_ascii(buf: bytes, header: PcdHeader, path: Path) -> np.ndarray:
    numbers, lines, last = data_rows(buf[header.data_offset :], header.data_line, path)
    values = parse_rows(lines, numbers, header.values_per_point, path, f"values (FIELDS {' '.join(header.fields)})")
    n = header.points
    if len(lines) > n:
        raise DataFormatError(f"POINTS says {n} but the data has more lines ({len(lines)})", path, numbers[n])
    if len(lines) < n:
        raise DataFormatError(f"POINTS says {n} but the data ends after {len(lines)} point(s)", path, last)
    return finite_cloud(values[:, [header.column_of(a) for a in ("x", "y", "z")]], path, numbers)


def _xyz(records: np.ndarray, names: list[str], path: Path) -> np.ndarray:
    with np.errstate(invalid="ignore"):  # signalling NaNs are reported by finite_cloud
        return finite_cloud(np.stack([records[n].astype(np.float64) for n in names], axis=1), path)


def _read_binary(buf: bytes, header: PcdHeader, path: Path) -> np.ndarray:
    dtype = header.record_dtype()
    expected, available = header.points * dtype.itemsize, len(buf) - header.data_offset
    if available < expected:
        reason = f"binary data truncated: {header.points} point(s) need {expected} bytes, the file has {available}"
        raise DataFormatError(reason, path)
    trailing = buf[header.data_offset + expected :]
    if trailing.strip(_WHITESPACE):
        raise DataFormatError(f"{len(trailing)} byte(s) after the {header.points} point(s) announced by POINTS", path)
    records = np.frombuffer(buf, dtype=dtype, count=header.points, offset=header.data_offset)
    return _xyz(records, [f"f{header.fields.index(a)}" for a in ("x", "y", "z")], path)


def _read_binary_compressed(buf: bytes, header: PcdHeader, path: Path) -> np.ndarray:
    """LZF-compressed data (structure of arrays), decoded by ``pypcd4`` after our own checks."""
    try:
        from pypcd4 import PointCloud
    except ImportError:
        raise DataFormatError(
            "DATA binary_compressed needs the optional package pypcd4 (pip install 'useek[pcd]'); "
            "ascii and binary PCD files are read without it",
            path,
        ) from None
    start, expected = header.data_offset, header.points * header.record_dtype().itemsize
    if len(buf) - start < 8:
        raise DataFormatError("binary_compressed data truncated: no size words", path)
    compressed, uncompressed = struct.unpack_from("<II", buf, start)
    if uncompressed != expected:
        reason = f"binary_compressed data holds {uncompressed} bytes, {header.points} point(s) need {expected}"
        raise DataFormatError(reason, path)
    if len(buf) - start - 8 < compressed:
        reason = f"binary_compressed data truncated: {compressed} compressed bytes announced, {len(buf) - start - 8} left"
        raise DataFormatError(reason, path)
    try:
        records = PointCloud.from_fileobj(io.BytesIO(buf)).pc_data
    except Exception as exc:  # pypcd4 / lzf raise assorted types on corrupt data
        raise DataFormatError(f"binary_compressed data is corrupt ({type(exc).__name__}: {exc})", path) from None
    return _xyz(records, ["x", "y", "z"], path)


# ----------------------------------------------------------------------------------------------
# writing


def write_pcd(
    path: str | os.PathLike[str],
    points: object,
    rgb: int | None = 16777215,
    binary: bool = False,
    *,
    precision: int | None = 6,
) -> None:
    """Write ``points`` as a PCD file in KeypointNet's layout.

    Args:
        path: destination; written atomically (temporary file + ``os.replace``).
        points: (N, 3) finite coordinates (stored as float32).
        rgb: packed colour stored for every point as an unsigned ``rgb`` field (KeypointNet uses
            16777215, white); ``None`` writes only ``x y z``.
        binary: ``DATA binary`` (exact float32) instead of ``DATA ascii``.
        precision: ascii decimals (KeypointNet's files use 6); ``None`` writes the shortest text
            that reads back to exactly the same float32 values.

    Raises:
        DataFormatError: invalid points (wrong shape, NaN/inf) or ``rgb`` not in ``[0, 2**32)``.
    """
    path = Path(path)
    pts = checked_points(points, path, min_points=0)
    if rgb is not None:
        if isinstance(rgb, bool) or not isinstance(rgb, (int, np.integer)) or not 0 <= int(rgb) < 2**32:
            raise DataFormatError(f"rgb must be an integer in [0, 2**32) or None, got {rgb!r}", path)
        rgb = int(rgb)
    if precision is not None and (isinstance(precision, bool) or int(precision) != precision or precision < 0):
        raise ValueError(f"precision must be a non-negative integer or None, got {precision!r}")
    n, extra = pts.shape[0], rgb is not None
    header = (
        f"VERSION .7\nFIELDS x y z{' rgb' * extra}\nSIZE 4 4 4{' 4' * extra}\nTYPE F F F{' U' * extra}\n"
        f"COUNT 1 1 1{' 1' * extra}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
        f"DATA {'binary' if binary else 'ascii'}\n"
    ).encode("ascii")
    if binary:
        rec = np.empty(n, dtype=[("xyz", "<f4", (3,))] + [("rgb", "<u4")] * extra)
        rec["xyz"] = pts
        if extra:
            rec["rgb"] = rgb
        atomic_write_bytes(path, header + rec.tobytes())
        return
    tail = f" {rgb}\n" if extra else "\n"
    if precision is None:
        rows = [f"{a} {b} {c}{tail}" for a, b, c in format_float32(pts).tolist()]
    else:
        template = f"%.{int(precision)}f %.{int(precision)}f %.{int(precision)}f{tail}"
        rows = [template % (a, b, c) for a, b, c in pts.astype(np.float64).tolist()]
    atomic_write_bytes(path, header + "".join(rows).encode("ascii"))
