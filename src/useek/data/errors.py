"""The one exception the data readers raise for a file whose content is wrong."""

from __future__ import annotations

import os
from pathlib import Path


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
        super().__init__(self._format())

    def _format(self) -> str:
        where = [] if self.path is None else [str(self.path)]
        if self.line is not None:
            where.append(f"line {self.line}")
        if self.column is not None:
            where.append(f"column {self.column}")
        if not where:
            return self.reason
        return f"{', '.join(where)}: {self.reason}"

    def __reduce__(self):  # keep the exception picklable (multiprocessing data loaders)
        return (type(self), (self.reason, self.path, self.line, self.column))
