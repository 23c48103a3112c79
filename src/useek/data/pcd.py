"""Point Cloud Data (``.pcd``) reader and writer, written for this project.

Only what the project needs: the ``x y z`` coordinates of unorganised or organised clouds stored
as ``DATA ascii``, ``DATA binary`` or ``DATA binary_compressed`` (LZF), little-endian. Every other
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

import os
import struct
import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from useek.data.errors import DataFormatError
from useek.geometry.validation import as_cloud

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
            wrong number of values or points, truncated binary data, NaN or infinite coordinates.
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


def _int_value(tokens: list[str], key: str, path: Path, line: int, minimum: int = 0) -> int:
    if len(tokens) != 1:
        raise DataFormatError(f"{key} needs exactly one integer, got {' '.join(tokens)!r}", path, line)
    try:
        value = int(tokens[0])
    except ValueError:
        raise DataFormatError(f"{key} is not an integer: {tokens[0]!r}", path, line) from None
    if value < minimum:
        raise DataFormatError(f"{key} must be >= {minimum}, got {value}", path, line)
    return value


def _parse_header(buf: bytes, path: Path) -> PcdHeader:
    values: dict[str, list[str]] = {}
    lines: dict[str, int] = {}
    pos = 0
    lineno = 0
    while "DATA" not in values:
        if pos >= len(buf):
            missing = [k for k in _REQUIRED if k not in values]
            raise DataFormatError(
                f"header ends without {', '.join(missing)} (not a PCD file?)", path, max(lineno, 1)
            )
        nl = buf.find(b"\n", pos)
        end = len(buf) if nl < 0 else nl
        raw = buf[pos:end]
        pos = end + 1
        lineno += 1
        try:
            text = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            raise DataFormatError("header line is not ASCII text (not a PCD file?)", path, lineno) from None
        if not text or text.startswith("#"):
            continue
        key, *rest = text.split()
        if key not in _KEYWORDS:
            raise DataFormatError(f"unknown header keyword {key[:40]!r} (not a PCD file?)", path, lineno)
        if key in values:
            raise DataFormatError(f"header keyword {key} appears twice", path, lineno)
        values[key] = rest
        lines[key] = lineno
    data_offset = min(pos, len(buf))

    missing = [k for k in _REQUIRED if k not in values]
    if missing:
        raise DataFormatError(f"header lacks {', '.join(missing)}", path, lines["DATA"])

    fields = tuple(values["FIELDS"])
    n = len(fields)
    if n == 0:
        raise DataFormatError("FIELDS lists no field", path, lines["FIELDS"])

    def per_field(key: str, default: list[str] | None = None) -> list[str]:
        toks = values.get(key, default)
        if toks is None or len(toks) != n:
            got = 0 if toks is None else len(toks)
            raise DataFormatError(f"{key} has {got} entries but FIELDS has {n}", path, lines.get(key))
        return toks

    try:
        sizes = tuple(int(t) for t in per_field("SIZE"))
    except ValueError:
        raise DataFormatError("SIZE entries must be integers", path, lines["SIZE"]) from None
    types = tuple(t.upper() for t in per_field("TYPE"))
    try:
        counts = tuple(int(t) for t in per_field("COUNT", ["1"] * n))
    except ValueError:
        raise DataFormatError("COUNT entries must be integers", path, lines["COUNT"]) from None
    for name, size, kind, count in zip(fields, sizes, types, counts):
        if kind not in _VALID_SIZES:
            raise DataFormatError(f"field {name!r} has unknown TYPE {kind!r}", path, lines["TYPE"])
        if size not in _VALID_SIZES[kind]:
            reason = f"field {name!r}: SIZE {size} is invalid for TYPE {kind}"
            raise DataFormatError(reason, path, lines["SIZE"])
        if count < 1:
            raise DataFormatError(f"field {name!r}: COUNT must be >= 1, got {count}", path, lines.get("COUNT"))

    width = _int_value(values["WIDTH"], "WIDTH", path, lines["WIDTH"])
    height = _int_value(values["HEIGHT"], "HEIGHT", path, lines["HEIGHT"])
    points = _int_value(values["POINTS"], "POINTS", path, lines["POINTS"])
    if width * height != points:
        raise DataFormatError(
            f"POINTS {points} does not match WIDTH x HEIGHT = {width} x {height}", path, lines["POINTS"]
        )

    viewpoint: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    if "VIEWPOINT" in values:
        try:
            viewpoint = tuple(float(t) for t in values["VIEWPOINT"])
        except ValueError:
            viewpoint = ()
        if len(viewpoint) != 7:
            raise DataFormatError("VIEWPOINT needs 7 numbers", path, lines["VIEWPOINT"])

    if len(values["DATA"]) != 1 or values["DATA"][0].lower() not in _DATA_KINDS:
        raise DataFormatError(
            f"DATA must be one of {', '.join(_DATA_KINDS)}, got {' '.join(values['DATA'])[:40]!r}",
            path,
            lines["DATA"],
        )

    for axis in ("x", "y", "z"):
        hits = [i for i, f in enumerate(fields) if f == axis]
        if len(hits) != 1:
            what = "no" if not hits else "more than one"
            raise DataFormatError(
                f"{what} {axis!r} field (FIELDS {' '.join(fields)}); x, y and z are required",
                path,
                lines["FIELDS"],
            )
        if counts[hits[0]] != 1:
            raise DataFormatError(f"field {axis!r} must have COUNT 1", path, lines.get("COUNT"))

    return PcdHeader(
        fields=fields,
        sizes=sizes,
        types=types,
        counts=counts,
        width=width,
        height=height,
        viewpoint=viewpoint,
        points=points,
        data=values["DATA"][0].lower(),
        data_offset=data_offset,
        data_line=lineno + 1,
    )


def _xyz_columns(header: PcdHeader) -> list[int]:
    return [header.column_of(a) for a in ("x", "y", "z")]


def _finish(xyz: np.ndarray, path: Path, row_to_line=None) -> np.ndarray:
    """Check finiteness (also after the float32 cast) and return float32 (N, 3)."""
    out = np.ascontiguousarray(xyz, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        out32 = out.astype(np.float32)
    bad = ~np.isfinite(out32).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        value = out[first].tolist()
        line = None if row_to_line is None else row_to_line(first)
        what = "NaN or infinite" if not np.isfinite(out[first]).all() else "out of float32 range"
        raise DataFormatError(
            f"{int(bad.sum())} point(s) have {what} coordinates (first: point {first}, {value})", path, line
        )
    return out32


def _read_ascii(buf: bytes, header: PcdHeader, path: Path) -> np.ndarray:
    data = buf[header.data_offset :]
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        line = header.data_line + data[: exc.start].count(b"\n")
        raise DataFormatError("non-ASCII byte in ascii data", path, line) from None
    lines = text.split("\n")
    ncols = header.values_per_point

    def row_to_line(row: int) -> int:
        seen = -1
        for i, ln in enumerate(lines):
            if ln.strip():
                seen += 1
                if seen == row:
                    return header.data_line + i
        return header.data_line + len(lines) - 1

    if not text.strip():
        values = np.empty((0, ncols), dtype=np.float64)
    else:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                values = np.loadtxt(lines, dtype=np.float64, comments=None, ndmin=2)
        except ValueError as exc:
            _locate_ascii_error(lines, header, path, ncols, str(exc))
            raise AssertionError("unreachable")  # pragma: no cover
    if values.shape[0] and values.shape[1] != ncols:
        raise DataFormatError(
            f"expected {ncols} values per point (FIELDS {' '.join(header.fields)}), got {values.shape[1]}",
            path,
            row_to_line(0),
        )
    rows = values.shape[0]
    if rows != header.points:
        if rows > header.points:
            raise DataFormatError(
                f"POINTS says {header.points} but the data has more lines ({rows})",
                path,
                row_to_line(header.points),
            )
        last = header.data_line + max(len(lines) - 1, 0)
        raise DataFormatError(
            f"POINTS says {header.points} but the data ends after {rows} point(s)", path, last
        )
    return _finish(values[:, _xyz_columns(header)], path, row_to_line)


def _locate_ascii_error(lines: list[str], header: PcdHeader, path: Path, ncols: int, fallback: str) -> None:
    """Find the first bad ascii data line and raise a located error (slow path, errors only)."""
    for i, ln in enumerate(lines):
        tokens = ln.split()
        if not tokens:
            continue
        lineno = header.data_line + i
        if len(tokens) != ncols:
            raise DataFormatError(
                f"expected {ncols} values (FIELDS {' '.join(header.fields)}), got {len(tokens)}", path, lineno
            )
        for j, tok in enumerate(tokens):
            try:
                float(tok)
                ok = "_" not in tok
            except ValueError:
                ok = False
            if not ok:
                reason = f"non-numeric value {tok[:40]!r} (value {j + 1} of {ncols})"
                raise DataFormatError(reason, path, lineno)
    raise DataFormatError(f"cannot parse ascii data: {fallback}", path, header.data_line)


def _check_size(available: int, expected: int, header: PcdHeader, path: Path, what: str) -> None:
    if available < expected:
        raise DataFormatError(
            f"{what} truncated: {header.points} point(s) need {expected} bytes, the file has {available}", path
        )


def _read_binary(buf: bytes, header: PcdHeader, path: Path) -> np.ndarray:
    dtype = header.record_dtype()
    expected = header.points * dtype.itemsize
    available = len(buf) - header.data_offset
    _check_size(available, expected, header, path, "binary data")
    trailing = buf[header.data_offset + expected :]
    if trailing.strip(_WHITESPACE):
        raise DataFormatError(
            f"{len(trailing)} byte(s) after the {header.points} point(s) announced by POINTS", path
        )
    records = np.frombuffer(buf, dtype=dtype, count=header.points, offset=header.data_offset)
    names = [f"f{header.fields.index(a)}" for a in ("x", "y", "z")]
    if not header.points:
        return np.empty((0, 3), dtype=np.float32)
    with np.errstate(invalid="ignore"):  # signalling NaNs are reported by _finish
        xyz = np.stack([records[n].astype(np.float64) for n in names], axis=1)
    return _finish(xyz, path)


def _read_binary_compressed(buf: bytes, header: PcdHeader, path: Path) -> np.ndarray:
    dtype = header.record_dtype()
    expected = header.points * dtype.itemsize
    start = header.data_offset
    if len(buf) - start < 8:
        raise DataFormatError("binary_compressed data truncated: no size words", path)
    compressed, uncompressed = struct.unpack_from("<II", buf, start)
    if uncompressed != expected:
        raise DataFormatError(
            f"binary_compressed data holds {uncompressed} bytes, {header.points} point(s) need {expected}", path
        )
    _check_size(len(buf) - start - 8, compressed, header, path, "binary_compressed data")
    raw = _lzf_decompress(buf[start + 8 : start + 8 + compressed], uncompressed, path)
    # Structure of arrays: all values of field 0, then all of field 1, ...
    offset = 0
    columns: dict[str, np.ndarray] = {}
    for name, size, kind, count in zip(header.fields, header.sizes, header.types, header.counts):
        fmt = np.dtype(f"<{ {'F': 'f', 'U': 'u', 'I': 'i'}[kind]}{size}")
        nbytes = header.points * count * size
        if name in ("x", "y", "z"):
            with np.errstate(invalid="ignore"):
                column = np.frombuffer(raw, dtype=fmt, count=header.points, offset=offset)
                columns[name] = column.astype(np.float64)
        offset += nbytes
    xyz = np.stack([columns[a] for a in ("x", "y", "z")], axis=1)
    return _finish(xyz, path)


def _lzf_decompress(data: bytes, out_len: int, path: Path) -> bytes:
    """Decompress an LZF stream (liblzf format, as PCL writes it) of known output length."""
    out = bytearray()
    ip = 0
    n = len(data)
    while ip < n:
        ctrl = data[ip]
        ip += 1
        if ctrl < 32:  # literal run of ctrl + 1 bytes
            length = ctrl + 1
            if ip + length > n:
                raise DataFormatError("binary_compressed data is corrupt (literal run past the end)", path)
            out += data[ip : ip + length]
            ip += length
        else:  # back reference
            length = ctrl >> 5
            if length == 7:
                if ip >= n:
                    raise DataFormatError("binary_compressed data is corrupt (cut back reference)", path)
                length += data[ip]
                ip += 1
            if ip >= n:
                raise DataFormatError("binary_compressed data is corrupt (cut back reference)", path)
            ref = len(out) - ((ctrl & 0x1F) << 8) - data[ip] - 1
            ip += 1
            length += 2
            if ref < 0:
                raise DataFormatError("binary_compressed data is corrupt (reference before start)", path)
            if ref + length <= len(out):
                out += out[ref : ref + length]
            else:  # overlapping copy, byte by byte
                for k in range(length):
                    out.append(out[ref + k])
        if len(out) > out_len:
            break
    if len(out) != out_len:
        raise DataFormatError(
            f"binary_compressed data decompresses to {len(out)} bytes, expected {out_len}", path
        )
    return bytes(out)


# ----------------------------------------------------------------------------------------------
# writing


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and ``os.replace``.

    Readers never see a half-written file; the folder is created when missing. (Internal helper
    shared by the writers of :mod:`useek.data`.)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def format_float32(values: np.ndarray) -> np.ndarray:
    """Shortest decimal strings that read back to exactly the same float32 values."""
    return np.asarray(values, dtype=np.float32).astype(str)


def checked_points(points: object, path: Path, min_points: int = 1) -> np.ndarray:
    """``as_cloud`` for writers: float32 (N, 3), finite also in float32, else DataFormatError."""
    try:
        arr = as_cloud(points, min_points=min_points)
    except ValueError as exc:
        raise DataFormatError(f"cannot write this cloud: {exc}", path) from None
    with np.errstate(over="ignore"):
        out = arr.astype(np.float32)
    if not np.isfinite(out).all():
        raise DataFormatError("cannot write this cloud: coordinates exceed the float32 range", path)
    return out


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
    n = pts.shape[0]
    if rgb is None:
        fields, sizes, types, counts = "x y z", "4 4 4", "F F F", "1 1 1"
    else:
        fields, sizes, types, counts = "x y z rgb", "4 4 4 4", "F F F U", "1 1 1 1"
    header = (
        "VERSION .7\n"
        f"FIELDS {fields}\n"
        f"SIZE {sizes}\n"
        f"TYPE {types}\n"
        f"COUNT {counts}\n"
        f"WIDTH {n}\n"
        "HEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {n}\n"
        f"DATA {'binary' if binary else 'ascii'}\n"
    )
    if binary:
        if rgb is None:
            body = pts.astype("<f4").tobytes()
        else:
            rec = np.empty(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
            rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
            rec["rgb"] = rgb
            body = rec.tobytes()
        atomic_write_bytes(path, header.encode("ascii") + body)
        return
    tail = "" if rgb is None else f" {rgb}"
    if precision is None:
        text = format_float32(pts)
        rows = [f"{a} {b} {c}{tail}\n" for a, b, c in text.tolist()]
    else:
        template = f"%.{int(precision)}f %.{int(precision)}f %.{int(precision)}f{tail}\n"
        rows = [template % (a, b, c) for a, b, c in pts.astype(np.float64).tolist()]
    atomic_write_bytes(path, (header + "".join(rows)).encode("ascii"))
