"""Input checks shared by every public entry point that takes a point cloud."""

from __future__ import annotations

import numpy as np


def as_cloud(points: object, name: str = "points", min_points: int = 1) -> np.ndarray:
    """Return ``points`` as a float64 (N, 3) array after checking it.

    Args:
        points: anything ``np.asarray`` accepts.
        name: how the argument is called in error messages.
        min_points: the fewest points accepted.

    Raises:
        ValueError: wrong shape or dtype, NaN/inf values, or fewer than ``min_points`` points.
    """
    try:
        arr = np.asarray(points)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(f"{name}: cannot be read as an array ({exc})") from exc
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise ValueError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    if np.iscomplexobj(arr):
        raise ValueError(f"{name}: complex values are not coordinates")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {tuple(arr.shape)}")
    if arr.shape[0] < min_points:
        raise ValueError(f"{name}: needs at least {min_points} point(s), got {arr.shape[0]}")
    arr = arr.astype(np.float64, copy=False)
    if not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr)).any(axis=1).sum())
        raise ValueError(f"{name}: {bad} point(s) have NaN or infinite coordinates")
    return arr


def as_transform(matrix: object, name: str = "transform", atol: float = 1e-4) -> np.ndarray:
    """Return ``matrix`` as a float64 4x4 rigid transform after checking it.

    Raises:
        ValueError: not 4x4, not finite, bottom row not (0, 0, 0, 1), or the rotation block is not
            orthonormal with determinant +1 (within ``atol``).
    """
    try:
        arr = np.asarray(matrix, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:  # ragged lists, strings, objects
        raise ValueError(f"{name}: expected a 4x4 matrix of numbers ({exc})") from None
    if arr.shape != (4, 4):
        raise ValueError(f"{name}: expected a 4x4 matrix, got shape {tuple(arr.shape)}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or infinite values")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0], atol=atol):
        raise ValueError(f"{name}: bottom row must be [0, 0, 0, 1], got {arr[3].tolist()}")
    check_rotation(arr[:3, :3], name=f"{name} rotation block", atol=atol)
    return arr


def check_rotation(rotation: np.ndarray, name: str = "rotation", atol: float = 1e-4) -> None:
    """Raise ``ValueError`` unless ``rotation`` is a proper 3x3 rotation matrix."""
    rot = np.asarray(rotation, dtype=np.float64)
    if rot.shape != (3, 3):
        raise ValueError(f"{name}: expected shape (3, 3), got {tuple(rot.shape)}")
    if not np.allclose(rot @ rot.T, np.eye(3), atol=atol):
        raise ValueError(f"{name}: is not orthonormal")
    if np.linalg.det(rot) < 0:
        raise ValueError(f"{name}: is a reflection (determinant -1), not a rotation")


def check_count(k: int, n: int, what: str = "samples") -> None:
    """Raise ``ValueError`` unless ``1 <= k <= n``."""
    if int(k) != k or k < 1:
        raise ValueError(f"number of {what} must be a positive integer, got {k!r}")
    if k > n:
        raise ValueError(f"asked for {k} {what} but the cloud has only {n} points")
