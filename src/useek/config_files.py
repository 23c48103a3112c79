"""Declared data files (YAML): read one into a mapping, or fail naming the file."""

from __future__ import annotations

from pathlib import Path
from typing import Any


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


__all__ = ["read_yaml_mapping"]
