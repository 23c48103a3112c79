"""Robot self-filter: remove the points of a cloud that lie on the robot itself.

Each collision part of the robot (:class:`~useek.robot.urdf.RobotModel`: convex hulls in the link
frames) is posed by forward kinematics from the joint state and inflated by ``margin``; a point
inside any inflated part is the robot's. This is the standard filter of real robots' depth
pipelines, and it needs only the URDF and a joint state, no simulator. The inflation is that of
each hull's half-spaces (every face pushed out by ``margin``), a slight over-estimate of the true
Minkowski sum at the corners, which errs on the side of removing.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from useek.robot.urdf import RobotModel

#: Default inflation (m): covers the gap between visual and collision meshes and depth noise.
SELF_FILTER_MARGIN = 0.01


def robot_points(points: np.ndarray, model: RobotModel, joint_state: Mapping[str, float], margin: float = SELF_FILTER_MARGIN, base: np.ndarray | None = None) -> np.ndarray:
    """A boolean mask (N,): True where a point (world frame, (N, 3)) lies inside the robot's
    collision parts inflated by ``margin`` (m), the robot posed by ``joint_state`` with its base at
    ``base`` (default: the world origin).

    Raises:
        ValueError: points not (N, 3), a negative or non-finite margin, or a bad joint state.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points: expected shape (N, 3), got {P.shape}")
    if not (np.isfinite(margin) and margin >= 0):
        raise ValueError(f"margin must be a finite number >= 0, got {margin}")
    poses = model.link_poses(joint_state, base)
    inside = np.zeros(len(P), dtype=bool)
    for part in model.parts:
        T = poses[part.link]
        centre = T[:3, :3] @ part.centre + T[:3, 3]
        near = np.flatnonzero(np.linalg.norm(P - centre, axis=1) <= part.radius + margin)
        if len(near) == 0:
            continue
        local = (P[near] - T[:3, 3]) @ T[:3, :3]  # world -> link frame
        inside[near[(local @ part.normals.T + part.offsets).max(axis=1) <= margin]] = True
    return inside


def without_robot(points: np.ndarray, model: RobotModel, joint_state: Mapping[str, float], margin: float = SELF_FILTER_MARGIN, base: np.ndarray | None = None) -> np.ndarray:
    """The points (M, 3) that are not the robot's (see :func:`robot_points`)."""
    P = np.asarray(points)
    return P[~robot_points(P, model, joint_state, margin, base)]


__all__ = ["SELF_FILTER_MARGIN", "robot_points", "without_robot"]
