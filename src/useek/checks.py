"""Strict checks of config and settings fields: one validator for every dataclass of the package.

Every config (``models``) and settings dataclass calls these in ``__post_init__``; error messages
name the field. The rules are strict:

* an integer field takes an ``int`` (or numpy integer), or a float with an integral value
  (JSON writes ``256.0`` for some integers); ``256.7``, ``True`` and ``"256"`` are refused;
* a float field takes an ``int``, ``float`` or numpy number, not a bool or a string, and must be
  finite unless said otherwise;
* a bool field takes only ``True``/``False`` (or a numpy bool), not ``0``/``1``.

:func:`check_fields` applies these rules to every field of a dataclass instance whose annotation
is ``int``, ``float``, ``bool``, an ``X | None`` of them, or a tuple/list of them, and stores the
normalised values (also on frozen dataclasses). Range checks stay with each class, through the
``minimum`` and ``low``/``high`` arguments of :func:`as_int` and :func:`as_float`.

This module imports nothing of the package, so any layer may use it.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import types
import typing
from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import Any

import numpy as np

__all__ = [
    "JsonConfig",
    "as_bool",
    "as_float",
    "as_int",
    "as_ints",
    "check_config_keys",
    "check_fields",
    "set_field",
]


def as_int(value: Any, name: str, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int (see the module docstring), at least ``minimum`` / at most ``maximum``."""
    integral_float = isinstance(value, float) and value.is_integer()
    if isinstance(value, bool) or not (isinstance(value, numbers.Integral) or integral_float):
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    out = int(value)
    if minimum is not None and out < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {out}")
    if maximum is not None and out > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {out}")
    return out


def as_float(
    value: Any,
    name: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    finite: bool = True,
) -> float:
    """``value`` as a float in the interval from ``low`` to ``high`` (closed unless ``*_open``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    out = float(value)
    if math.isnan(out) or (finite and math.isinf(out)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    too_low = low is not None and (out <= low if low_open else out < low)
    too_high = high is not None and (out >= high if high_open else out > high)
    if too_low or too_high:
        left = "(" if low_open or low is None else "["
        right = ")" if high_open or high is None else "]"
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        raise ValueError(f"{name} must be in {left}{lo}, {hi}{right}, got {out:g}")
    return out


def as_bool(value: Any, name: str) -> bool:
    """``value`` as a bool; only ``True``/``False`` (or numpy bools) are accepted."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected a bool, got {value!r}")
    return bool(value)


def as_ints(values: Any, name: str, minimum: int | None = 1, allow_empty: bool = True) -> tuple[int, ...]:
    """A sequence of integers (each at least ``minimum``) as a tuple."""
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, Sequence):
        raise ValueError(f"{name}: expected a sequence of integers, got {values!r}")
    out = tuple(as_int(v, f"{name} entry", minimum) for v in values)
    if not out and not allow_empty:
        raise ValueError(f"{name}: needs at least one entry")
    return out


def check_config_keys(cls: type, data: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``data`` after checking it is a mapping with only fields of dataclass ``cls``."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{cls.__name__}.from_dict: expected a dict, got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"{cls.__name__}.from_dict: unknown keys {sorted(unknown)}")
    return dict(data)


class JsonConfig:
    """Mixin of config dataclasses: ``to_dict`` gives plain JSON types (tuples as lists, nested
    configs as their dicts, in field order) and ``from_dict`` refuses unknown keys, so that
    ``Config.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg``."""

    def to_dict(self) -> dict[str, Any]:
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Any:
        return cls(**check_config_keys(cls, data))


def _plain(value: Any) -> Any:
    if hasattr(value, "to_dict"):
        return value.to_dict()
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


def set_field(obj: Any, name: str, value: Any) -> None:
    """Set a field of a dataclass instance, frozen or not (for ``__post_init__``)."""
    object.__setattr__(obj, name, value)


# ----------------------------------------------------------------------------------------------
# Annotation-driven checks
# ----------------------------------------------------------------------------------------------

_SCALARS = {int: as_int, float: as_float, bool: as_bool}


@lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _checked(value: Any, hint: Any, name: str) -> Any:
    """``value`` checked against ``hint``; hints this module does not know pass through."""
    if hint in _SCALARS:
        return _SCALARS[hint](value, name)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        known = [a for a in args if a is not type(None)]
        return _checked(value, known[0], name) if len(known) == 1 else value
    if origin in (tuple, list) and args:
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
            return value  # not a sequence: the class's own checks (or its users) decide
        if origin is tuple and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ValueError(f"{name}: expected {len(args)} values, got {len(value)}")
            items = [_checked(v, a, f"{name} entry") for v, a in zip(value, args)]
        else:
            items = [_checked(v, args[0], f"{name} entry") for v in value]
        return tuple(items) if origin is tuple else items
    return value


def check_fields(obj: Any) -> None:
    """Check every int, float and bool field of dataclass ``obj`` (also inside ``X | None``,
    tuples and lists) with :func:`as_int`, :func:`as_float` and :func:`as_bool`, and store the
    normalised values. Fields of other types are left to the class."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        checked = _checked(value, hints[f.name], f.name)
        if checked is not value:
            set_field(obj, f.name, checked)
