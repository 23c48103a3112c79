"""Sensor-like degradations of a cloud for the robustness benchmark (pure numpy, seeded).

Each takes a cloud (N, 3), a level and a generator and returns a new cloud; the ground-truth
keypoints are not touched. Levels are fractions of the cloud's bounding-box diagonal (noise), of
its point count (outliers), or plain counts (points). Partial views rendered by simulated depth
cameras live in :mod:`useek.sim.cameras` (they need the mesh).
"""

from __future__ import annotations

import numpy as np

from useek.geometry.validation import as_cloud


def _diagonal(P: np.ndarray) -> float:
    return float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))


def _direction(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def gaussian_noise(points: np.ndarray, level: float, rng: np.random.Generator) -> np.ndarray:
    """Add isotropic Gaussian noise of standard deviation ``level`` x the bounding-box diagonal."""
    P = as_cloud(points)
    return P + rng.normal(0.0, level * _diagonal(P), size=P.shape)


def add_outliers(points: np.ndarray, level: float, rng: np.random.Generator) -> np.ndarray:
    """Add ``level`` x N points drawn uniformly in the bounding box (shuffled in; level 0 returns
    the cloud unchanged, in its order)."""
    P = as_cloud(points)
    n = int(round(level * P.shape[0]))
    if n == 0:
        return P.copy()
    extra = rng.uniform(P.min(axis=0), P.max(axis=0), size=(n, 3))
    out = np.concatenate([P, extra])
    return out[rng.permutation(out.shape[0])]


def nonuniform_density(points: np.ndarray, level: float, rng: np.random.Generator) -> np.ndarray:
    """Thin the cloud along a random direction: a point at normalised position ``u`` in [0, 1]
    along it is kept with probability ``exp(-level * u)`` (level 0 keeps everything)."""
    P = as_cloud(points)
    proj = P @ _direction(rng)
    u = (proj - proj.min()) / max(float(np.ptp(proj)), 1e-12)
    keep = rng.random(P.shape[0]) < np.exp(-level * u)
    return P[keep] if keep.sum() >= 16 else P[np.argsort(u)[:16]]


def fewer_points(points: np.ndarray, count: float, rng: np.random.Generator) -> np.ndarray:
    """A uniform random subset of ``count`` points (a sparser sensor; all points if fewer)."""
    P = as_cloud(points)
    n = int(count)
    return P if n >= P.shape[0] else P[np.sort(rng.choice(P.shape[0], size=n, replace=False))]


def cut_slab(points: np.ndarray, level: float, rng: np.random.Generator) -> np.ndarray:
    """Remove a slab ``level`` x the extent thick, across a random direction, centred on a
    random point of the cloud (a missing part, like half a wing; level 0 removes nothing)."""
    P = as_cloud(points)
    if level <= 0:
        return P.copy()
    d = _direction(rng)
    proj = P @ d
    centre = proj[rng.integers(P.shape[0])]
    half = 0.5 * level * float(np.ptp(proj))
    keep = np.abs(proj - centre) > half
    return P[keep] if keep.sum() >= 16 else P


def add_table_plane(points: np.ndarray, level: float, rng: np.random.Generator) -> np.ndarray:
    """Add ``level`` x N points on a plane touching the cloud from below along a random
    direction, in a square of side 1.5 x the bounding-box diagonal under the object: the table
    a depth camera sees when nothing segments the object out (shuffled in)."""
    P = as_cloud(points)
    n = int(round(level * P.shape[0]))
    if n == 0:
        return P.copy()
    down = _direction(rng)
    a = np.cross(down, [1.0, 0.0, 0.0] if abs(down[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(down, a)
    depth = P @ down
    centre = P.mean(axis=0) + (depth.max() - P.mean(axis=0) @ down) * down  # on the plane, under the centroid
    half = 0.75 * _diagonal(P)
    uv = rng.uniform(-half, half, size=(n, 2))
    out = np.concatenate([P, centre + uv[:, :1] * a + uv[:, 1:] * b])
    return out[rng.permutation(out.shape[0])]


#: Degradation axes of the robustness benchmark: name -> (function, levels, level label).
AXES = {
    "noise": (gaussian_noise, (0.0, 0.005, 0.01, 0.02), "noise std / bbox diagonal"),
    "outliers": (add_outliers, (0.0, 0.02, 0.05, 0.10), "outliers / points"),
    "density": (nonuniform_density, (0.0, 1.0, 2.0, 4.0), "thinning strength"),
    "points": (fewer_points, (2048, 1024, 512, 256), "points"),
    "slab": (cut_slab, (0.0, 0.1, 0.2, 0.3), "slab thickness / extent"),
    "table": (add_table_plane, (0.0, 0.25, 0.5, 1.0), "table points / object points"),
}

__all__ = ["AXES", "add_outliers", "add_table_plane", "cut_slab", "fewer_points", "gaussian_noise", "nonuniform_density"]
