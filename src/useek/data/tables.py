"""Located parsing shared by the cloud readers: header lines, numeric text rows, final checks.

Every function raises :class:`~useek.io.DataFormatError` naming the file and, where a line is to
blame, its 1-based number; the PCD, PLY and XYZ readers build on them.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from useek.geometry.validation import as_cloud
from useek.io import DataFormatError

__all__ = ["checked_points", "data_rows", "finite_cloud", "format_float32", "header_lines", "parse_rows"]

Rows = Sequence[tuple[int, Sequence[str]]]
"""Tokenised text rows: ``(1-based line number, tokens)``."""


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


def data_rows(data: bytes, first_line: int, path: Path) -> tuple[list[tuple[int, list[str]]], int]:
    """The non-blank lines of an ascii data block as tokenised rows, and its last line number."""
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        raise DataFormatError("non-ASCII byte in ascii data", path, first_line + data[: exc.start].count(b"\n")) from None
    lines = text.split("\n")
    rows = [(first_line + i, toks) for i, ln in enumerate(lines) if (toks := ln.split())]
    return rows, first_line + max(len(lines) - 1, 0)


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return "_" not in token  # Python accepts 1_000, no point-cloud format does


def parse_rows(rows: Rows, ncols: int, path: Path, what: str = "values", *, exact: bool = True) -> np.ndarray:
    """float64 ``(len(rows), ncols)`` of the first ``ncols`` tokens of each row.

    ``exact``: every row holds exactly ``ncols`` tokens (else at least ``ncols``, and the rest are
    ignored). The first row with a wrong count or a non-numeric token raises, with its line.
    """
    if not rows:
        return np.empty((0, ncols))
    try:
        if not any("_" in tok for _, toks in rows for tok in toks[:ncols]):
            values = np.array([toks if exact else toks[:ncols] for _, toks in rows], dtype=np.float64)
            if values.ndim == 2 and values.shape[1] == ncols:
                return values
    except ValueError:
        pass
    for line, toks in rows:  # slow path: find and locate the first bad row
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
