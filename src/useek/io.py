"""File plumbing shared by every reader and writer: atomic writes, text and JSON reads.

* :func:`atomic_write_bytes` writes through a temporary file in the destination folder, fsyncs it
  and moves it into place with ``os.replace``: a reader (or a kill) never sees half a file.
* :func:`read_text` and :func:`read_json` raise :class:`DataFormatError` naming the file, and the
  line (and column) where the content is to blame.

This module imports nothing else of ``useek``, so every layer may use it.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "DataFormatError", "atomic_write_bytes", "atomic_write_json", "atomic_write_text", "category_path", "labelled_path", "print_or_write", "read_json",
    "read_text", "read_yaml_mapping", "unique_pairs",
]

_UMASK = os.umask(0o022)
os.umask(_UMASK)


class DataFormatError(ValueError):
    """A data file exists but its content is malformed.

    The message always names the file, and the line (and column) when they are known, in the
    form ``"<path>, line 12, column 3: <reason>"``, so that a user can open the file at the
    right place.

    Attributes:
        path: the offending file (``None`` when the data did not come from a file).
        line: 1-based line number, or ``None``.
        column: 1-based column number, or ``None``.
        reason: the message without the location prefix.
    """

    def __init__(
        self,
        reason: str,
        path: str | os.PathLike[str] | None = None,
        line: int | None = None,
        column: int | None = None,
    ) -> None:
        self.reason = str(reason)
        self.path = None if path is None else Path(path)
        self.line = None if line is None else int(line)
        self.column = None if column is None else int(column)
        where = [] if self.path is None else [str(self.path)]
        where += [f"{name} {value}" for name, value in (("line", self.line), ("column", self.column)) if value is not None]
        super().__init__(f"{', '.join(where)}: {self.reason}" if where else self.reason)

    def __reduce__(self):  # keep the exception picklable (multiprocessing data loaders)
        return (type(self), (self.reason, self.path, self.line, self.column))


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically and durably.

    The bytes go to a temporary file in the same folder (created when missing), are flushed and
    fsynced, and the file is moved over ``path`` with ``os.replace``. On any error the temporary
    file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp's 0o600 would hide the file from other users
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Atomically write ``text`` as UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"))


def print_or_write(text: str, out: str | os.PathLike[str] | None) -> None:
    """Print ``text`` when ``out`` is None, else write it to ``out`` atomically and say where (a
    report script's ``--out``)."""
    if out is None:
        print(text, end="")
        return
    atomic_write_text(out, text)
    print(f"wrote {out}")


def labelled_path(spec: str) -> tuple[str, Path]:
    """``LABEL=PATH`` of a report script's repeatable option, split at the last ``=`` (a label may
    hold one, "W=0.3 relative=../runs/x"; a path may not). An ``argparse`` ``type=``.

    Raises:
        ValueError: no ``=``, or an empty label or path.
    """
    label, sep, path = spec.rpartition("=")
    return _checked_pair(spec, label, sep, path, "LABEL=PATH")


def category_path(spec: str) -> tuple[str, Path]:
    """``CATEGORY=PATH``, split at the first ``=`` (a category never holds one; a path may). An
    ``argparse`` ``type=``.

    Raises:
        ValueError: no ``=``, or an empty category or path.
    """
    category, sep, path = spec.partition("=")
    return _checked_pair(spec, category, sep, path, "CATEGORY=PATH")


def _checked_pair(spec: str, key: str, sep: str, path: str, form: str) -> tuple[str, Path]:
    if not sep or not key or not path:
        raise ValueError(f"expected {form}, got {spec!r}")
    return key, Path(path)


def unique_pairs(pairs: list[tuple[str, Path]], flag: str) -> dict[str, Path]:
    """``pairs`` (from :func:`labelled_path` / :func:`category_path`) as a dict, in their order.

    Raises:
        ValueError: a label given twice (the later would silently replace the earlier).
    """
    out: dict[str, Path] = {}
    for key, path in pairs:
        if key in out:
            raise ValueError(f"{flag}: {key!r} given twice ({out[key]} and {path})")
        out[key] = path
    return out


def atomic_write_json(path: str | os.PathLike[str], obj: Any, default: Callable[[Any], Any] | None = None) -> None:
    """Atomically write ``obj`` as indented JSON followed by a newline (``default`` as in
    :func:`json.dumps`: converts what JSON cannot hold)."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=default) + "\n")


def read_text(path: str | os.PathLike[str]) -> str:
    """The UTF-8 text of ``path`` (a leading byte-order mark is dropped).

    Raises:
        FileNotFoundError: no such file.
        DataFormatError: not UTF-8 (with the line of the first bad byte).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    raw = path.read_bytes()
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError("not UTF-8 text", path, raw[: exc.start].count(b"\n") + 1) from None


def read_json(path: str | os.PathLike[str], expect: type | tuple[type, ...] | None = dict) -> Any:
    """Parse the JSON file at ``path`` and check the type of its top-level value (``None``: any).

    Raises:
        FileNotFoundError: no such file.
        DataFormatError: not UTF-8, invalid JSON (with line and column), nested too deeply, or a
            top-level value that is not an ``expect``.
    """
    path = Path(path)
    try:
        obj = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"invalid JSON: {exc.msg}", path, exc.lineno, exc.colno) from None
    except RecursionError:
        raise DataFormatError("invalid JSON: nested too deeply", path) from None
    if expect is not None and not isinstance(obj, expect):
        names = " or ".join(t.__name__ for t in (expect if isinstance(expect, tuple) else (expect,)))
        raise DataFormatError(f"expected a JSON {names}, got {type(obj).__name__}", path)
    return obj


def read_yaml_mapping(path: str | Path, what: str) -> dict[str, Any]:
    """The top-level mapping of the YAML file ``path``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not valid YAML, or its top level is not a mapping (``what`` says what it
            should map, e.g. "categories to tasks").
    """
    import yaml

    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f"{file}: no such file")
    try:
        data = yaml.safe_load(file.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{file}: not valid YAML: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{file}: expected a mapping of {what}")
    return data
