"""Located parsing shared by the cloud readers: header lines, numeric text rows, final checks.

Every function raises :class:`~useek.io.DataFormatError` naming the file and, where a line is to
blame, its 1-based number; the PCD, PLY and XYZ readers build on them.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from useek.geometry.validation import as_cloud
from useek.io import DataFormatError

__all__ = ["checked_points", "data_rows", "finite_cloud", "format_float32", "header_lines", "parse_rows"]

def header_lines(buf: bytes, path: Path, kind: str) -> Iterator[tuple[int, str, int]]:
    """Yield ``(line number, stripped text, offset of the next line)`` for the lines of ``buf``.

    The caller stops at its format's end-of-header line; a non-ASCII line raises.
    """
    pos, lineno = 0, 0
    while pos < len(buf):
        nl = buf.find(b"\n", pos)
        end = len(buf) if nl < 0 else nl
        lineno += 1
        try:
            text = buf[pos:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise DataFormatError(f"header line is not ASCII text (not a {kind} file?)", path, lineno) from None
        pos = end + 1
        yield lineno, text, min(pos, len(buf))


def data_rows(data: bytes, first_line: int, path: Path) -> tuple[Sequence[int], list[str], int]:
    """Split an ascii data block: the line numbers and texts of its non-blank lines, and the
    number of its last line."""
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        raise DataFormatError("non-ASCII byte in ascii data", path, first_line + data[: exc.start].count(b"\n")) from None
    last = first_line + text.count("\n")
    lines = text.rstrip().split("\n")
    if all(map(str.strip, lines)):  # the usual case: no blank line before the end
        return range(first_line, first_line + len(lines)), lines, last
    lines = text.split("\n")
    kept = [i for i, ln in enumerate(lines) if ln and not ln.isspace()]
    return [first_line + i for i in kept], [lines[i] for i in kept], last


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return "_" not in token  # Python accepts 1_000, no point-cloud format does


def parse_rows(
    lines: Sequence[str],
    numbers: Sequence[int],
    ncols: int,
    path: Path,
    what: str = "values",
    *,
    exact: bool = True,
    split: Callable[[str], list[str]] = str.split,
) -> np.ndarray:
    """float64 ``(len(lines), ncols)``: the first ``ncols`` values of each text line.

    ``numbers`` are the lines' 1-based numbers in the file and ``split`` cuts a line into
    tokens. ``exact``: every line holds exactly ``ncols`` tokens (else at least ``ncols``, the
    rest ignored). The first line with a wrong count or a non-numeric token raises, located.
    """
    if not lines:
        return np.empty((0, ncols))
    if "_" not in "".join(lines):  # fast paths; numpy's parser matches float() but for "1_0"
        try:
            if exact and split is str.split:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    values = np.loadtxt(lines, dtype=np.float64, comments=None, ndmin=2)
            else:
                values = np.array([split(ln)[:ncols] for ln in lines], dtype=np.float64)
            if values.shape == (len(lines), ncols):
                return values
        except ValueError:
            pass
    for line, text in zip(numbers, lines):  # slow path: find and locate the first bad line
        toks = split(text)
        if len(toks) != ncols if exact else len(toks) < ncols:
            expected = f"{ncols}" if exact else f"at least {ncols}"
            raise DataFormatError(f"expected {expected} {what}, got {len(toks)}", path, line)
        for j, tok in enumerate(toks[:ncols]):
            if not _is_float(tok):
                raise DataFormatError(f"non-numeric value {tok[:40]!r} (value {j + 1} of {len(toks)})", path, line)
    raise AssertionError("unreachable")  # pragma: no cover


def finite_cloud(xyz: np.ndarray, path: Path, lines: Sequence[int] | None = None) -> np.ndarray:
    """``xyz`` as float32 ``(N, 3)``, refusing NaN, infinite and out-of-float32-range values.

    ``lines``: the line number of each point (text formats), named in the error.
    """
    out = np.ascontiguousarray(xyz, dtype=np.float64).reshape(-1, 3)
    with np.errstate(over="ignore", invalid="ignore"):
        out32 = out.astype(np.float32)
    bad = ~np.isfinite(out32).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        what = "NaN or infinite" if not np.isfinite(out[first]).all() else "out of float32 range"
        reason = f"{int(bad.sum())} point(s) have {what} coordinates (first: point {first}, {out[first].tolist()})"
        raise DataFormatError(reason, path, None if lines is None else lines[first])
    return out32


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
