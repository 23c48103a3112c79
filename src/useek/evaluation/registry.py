"""Registry of keypoint methods, so new detectors plug into the evaluator by name.

A method is any object with ``name: str`` and ``detect(points) -> (K, 3) array`` taking a cloud
in an arbitrary pose and returning keypoints in the same frame. Factories take the category name
and free keyword options (for example ``model=`` paths), so the CLI can build any method.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class KeypointMethod(Protocol):
    """What the evaluator needs of a keypoint detector."""

    name: str

    def detect(self, points: np.ndarray) -> np.ndarray:
        """Keypoints (K, 3) of an (N, 3) cloud, in the cloud's frame."""
        ...


MethodFactory = Callable[..., KeypointMethod]
_FACTORIES: dict[str, MethodFactory] = {}
_LAZY_MODULES = ("useek.baselines.iss", "useek.baselines.skeleton_merger", "useek.baselines.useek_method")


def register_method(name: str) -> Callable[[MethodFactory], MethodFactory]:
    """Decorator registering ``factory(category, **options) -> KeypointMethod`` under ``name``."""

    def deco(factory: MethodFactory) -> MethodFactory:
        _FACTORIES[name] = factory
        return factory

    return deco


def _import_builtin_methods() -> None:
    import importlib

    for module in _LAZY_MODULES:
        importlib.import_module(module)


def available_methods() -> list[str]:
    """Names of every registered method."""
    _import_builtin_methods()
    return sorted(_FACTORIES)


def build_method(name: str, category: str, **options: Any) -> KeypointMethod:
    """Instantiate the method registered as ``name`` for ``category``.

    Raises:
        ValueError: unknown method name (the message lists the known ones).
    """
    _import_builtin_methods()
    if name not in _FACTORIES:
        raise ValueError(f"unknown method {name!r}; available: {', '.join(available_methods())}")
    return _FACTORIES[name](category, **options)
