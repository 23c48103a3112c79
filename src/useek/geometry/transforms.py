"""Rotations and rigid (SE(3)) transforms as 3x3 / 4x4 numpy arrays.

Convention: a pose is ``world_T_frame``, a 4x4 homogeneous matrix mapping frame coordinates to
world coordinates; points are row vectors, so ``apply_transform(T, P) = P @ R.T + t``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from useek.geometry.validation import as_cloud, as_transform, check_rotation


def _rng(seed: int | np.random.Generator | None) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def random_rotation(seed: int | np.random.Generator | None = None) -> np.ndarray:
    """Draw a rotation uniformly from SO(3) (Haar measure), via a random unit quaternion."""
    return quaternion_to_matrix(_rng(seed).normal(size=4))


def random_rotations(count: int, seed: int | np.random.Generator | None = None) -> np.ndarray:
    """Draw ``count`` Haar-uniform rotations, shape (count, 3, 3).

    The same draws as ``count`` calls of :func:`random_rotation` on one generator.
    """
    if not count:
        return np.zeros((0, 3, 3))
    q = _rng(seed).normal(size=(count, 4))
    return Rotation.from_quat(np.roll(q, -1, axis=1)).as_matrix()


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` (normalised here; scipy's ``Rotation``)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,):
        raise ValueError(f"quaternion: expected shape (4,), got {tuple(q.shape)}")
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError("quaternion: has zero or non-finite norm")
    return Rotation.from_quat(np.roll(q, -1)).as_matrix()  # scipy orders (x, y, z, w)


def axis_angle_to_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about ``axis`` (scipy's ``Rotation.from_rotvec``)."""
    axis = np.asarray(axis, dtype=np.float64)
    n = np.linalg.norm(axis) if axis.shape == (3,) else 0.0
    if n < 1e-12:
        raise ValueError("axis: expected a non-zero 3-vector")
    return Rotation.from_rotvec(axis / n * float(angle)).as_matrix()


def rotation_angle(rotation: np.ndarray) -> float:
    """Angle in radians (0..pi) of a rotation matrix."""
    cos = (np.trace(np.asarray(rotation, dtype=np.float64)) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def pose_error(pose: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """``(position distance, rotation angle)`` between two 4x4 poses."""
    return float(np.linalg.norm(pose[:3, 3] - reference[:3, 3])), float(rotation_angle(reference[:3, :3].T @ pose[:3, :3]))


def make_transform(rotation: np.ndarray | None = None, translation: np.ndarray | None = None) -> np.ndarray:
    """Build a 4x4 transform from a rotation (default identity) and translation (default 0)."""
    T = np.eye(4)
    if rotation is not None:
        check_rotation(rotation)
        T[:3, :3] = rotation
    if translation is not None:
        t = np.asarray(translation, dtype=np.float64)
        if t.shape != (3,):
            raise ValueError(f"translation: expected shape (3,), got {tuple(t.shape)}")
        T[:3, 3] = t
    return T


def random_transform(
    seed: int | np.random.Generator | None = None, translation_range: float = 0.5
) -> np.ndarray:
    """A Haar-random rotation with a translation uniform in ``[-range, range]^3``."""
    rng = _rng(seed)
    rot = random_rotation(rng)
    return make_transform(rot, rng.uniform(-translation_range, translation_range, size=3))


def invert_transform(transform: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (uses the transpose, not a general inverse)."""
    T = as_transform(transform)
    inv = np.eye(4)
    inv[:3, :3] = T[:3, :3].T
    inv[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return inv


def apply_transform(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to an (N, 3) cloud; returns float64 (N, 3).

    Example:
        >>> import numpy as np
        >>> quarter_turn = axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), np.pi / 2)
        >>> T = make_transform(quarter_turn, [1.0, 0.0, 0.0])
        >>> apply_transform(T, [[1.0, 0.0, 0.0]]).round(6)
        array([[1., 1., 0.]])
        >>> np.allclose(apply_transform(invert_transform(T), apply_transform(T, [[0.3, -2.0, 5.0]])), [[0.3, -2.0, 5.0]])
        True
    """
    T = as_transform(transform)
    P = as_cloud(points, min_points=0) if np.asarray(points).size == 0 else as_cloud(points)
    return P @ T[:3, :3].T + T[:3, 3]


def transform_frames(transform: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Left-multiply one 4x4 frame or a stack (M, 4, 4) of frames by ``transform``."""
    T = as_transform(transform)
    F = np.asarray(frames, dtype=np.float64)
    if F.shape[-2:] != (4, 4):
        raise ValueError(f"frames: expected shape (4, 4) or (M, 4, 4), got {tuple(F.shape)}")
    return T @ F


def rigid_fit(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The rigid transform (4x4, no scale) that best maps ``source`` (K, 3) onto ``target``
    (K, 3) in least squares, point ``k`` to point ``k`` (Kabsch with a proper rotation).

    Raises:
        ValueError: mismatched shapes, fewer than 3 points, or non-finite values.
    """
    A, B = np.asarray(source, dtype=np.float64), np.asarray(target, dtype=np.float64)
    if A.shape != B.shape or A.ndim != 2 or A.shape[1] != 3:
        raise ValueError(f"rigid_fit needs two (K, 3) arrays of the same shape, got {A.shape} and {B.shape}")
    if A.shape[0] < 3:
        raise ValueError(f"rigid_fit needs at least 3 corresponding points, got {A.shape[0]}")
    if not (np.isfinite(A).all() and np.isfinite(B).all()):
        raise ValueError("rigid_fit: the points contain NaN or inf")
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    return make_transform(R, cb - R @ ca)


def robust_rigid_fit(source: np.ndarray, target: np.ndarray, inlier_distance: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rigid_fit` that tolerates wrong correspondences: every triple of points (all of
    them for K <= 10) proposes a fit, the proposal with the most points within
    ``inlier_distance`` (ties: the lower residual) wins, and its inliers are refitted.

    Returns:
        ``(transform 4x4, inlier mask (K,))``.

    Raises:
        ValueError: as :func:`rigid_fit`, or a non-positive ``inlier_distance``.
    """
    from itertools import combinations

    A, B = np.asarray(source, dtype=np.float64), np.asarray(target, dtype=np.float64)
    best = rigid_fit(A, B)  # validates
    if not inlier_distance > 0:
        raise ValueError(f"inlier_distance must be positive, got {inlier_distance}")
    K = A.shape[0]
    triples = list(combinations(range(K), 3))
    if len(triples) > 120:
        rng = np.random.default_rng(0)
        triples = [tuple(rng.choice(K, 3, replace=False)) for _ in range(120)]
    best_key = (-1, np.inf)
    for tri in triples:
        idx = list(tri)
        if np.linalg.matrix_rank(A[idx] - A[idx].mean(axis=0), tol=1e-9) < 2:
            continue
        T = rigid_fit(A[idx], B[idx])
        err = np.linalg.norm(A @ T[:3, :3].T + T[:3, 3] - B, axis=1)
        inliers = err <= inlier_distance
        key = (int(inliers.sum()), float(err[inliers].sum()))
        if key[0] > best_key[0] or (key[0] == best_key[0] and key[1] < best_key[1]):
            best_key, best = key, T
    err = np.linalg.norm(A @ best[:3, :3].T + best[:3, 3] - B, axis=1)
    inliers = err <= inlier_distance
    if inliers.sum() >= 3:
        best = rigid_fit(A[inliers], B[inliers])
    return best, inliers
