"""Cloud normalisations and their inverses.

Two frames are used in the project:

* :func:`normalize_unit_sphere` is the rotation-invariant normalisation used everywhere a model
  sees a cloud (teacher training, labelling, student training, inference): subtract the
  centroid, divide by the largest point norm. Rotating or translating the input changes the
  result only by the same rotation, so models see the same shape in every pose.
* :func:`normalize_bounding_box` maps a cloud to KeypointNet's frame (bounding-box centre at the
  origin, diagonal 1). It is not rotation-invariant and is only used to write data sets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.geometry.validation import as_cloud


@dataclass(frozen=True)
class Normalization:
    """A similarity ``x -> (x - center) / scale`` and its inverse."""

    center: np.ndarray
    scale: float

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map input-frame points to the normalised frame."""
        return (np.asarray(points, dtype=np.float64) - self.center) / self.scale

    def invert(self, points: np.ndarray) -> np.ndarray:
        """Map normalised-frame points back to the input frame."""
        return np.asarray(points, dtype=np.float64) * self.scale + self.center


def normalize_unit_sphere(points: np.ndarray, eps: float = 1e-9) -> tuple[np.ndarray, Normalization]:
    """Centre on the centroid and scale so the farthest point has norm 1.

    Raises:
        ValueError: invalid cloud, or all points coincide (no scale can be defined).
    """
    P = as_cloud(points)
    center = P.mean(axis=0)
    radius = float(np.linalg.norm(P - center, axis=1).max())
    if radius < eps:
        raise ValueError("points: all points coincide; the cloud has no extent to normalise")
    norm = Normalization(center=center, scale=radius)
    return norm.apply(P), norm


def normalize_bounding_box(points: np.ndarray, eps: float = 1e-9) -> tuple[np.ndarray, Normalization]:
    """Centre the axis-aligned bounding box at the origin and scale its diagonal to 1."""
    P = as_cloud(points)
    lo, hi = P.min(axis=0), P.max(axis=0)
    diagonal = float(np.linalg.norm(hi - lo))
    if diagonal < eps:
        raise ValueError("points: all points coincide; the cloud has no extent to normalise")
    norm = Normalization(center=(lo + hi) / 2.0, scale=diagonal)
    return norm.apply(P), norm
