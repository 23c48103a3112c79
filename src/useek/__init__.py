"""useek: unsupervised SE(3)-equivariant 3D keypoints for one-shot manipulation.

The public entry point is :class:`useek.Detector` (``Detector.load(name_or_path).detect(points)``).
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["Detector", "Keypoints", "__version__"]


def __getattr__(name: str):  # lazy: importing useek does not import torch
    if name in ("Detector", "Keypoints"):
        from useek import detector

        return getattr(detector, name)
    raise AttributeError(f"module 'useek' has no attribute {name!r}")
