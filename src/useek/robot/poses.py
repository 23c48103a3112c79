"""Poses in ROS conventions: a 4x4 ``world_T_frame`` as the position and (x, y, z, w) quaternion of
a ``geometry_msgs/Pose``, with the frame it is expressed in (a ``PoseStamped`` header's ``frame_id``)."""

from __future__ import annotations

import numpy as np


def ros_pose(pose: np.ndarray, frame_id: str) -> dict[str, object]:
    """``{"frame_id", "position": [x, y, z], "orientation_xyzw": [x, y, z, w]}`` of a 4x4 pose.

    Example:
        >>> import numpy as np
        >>> pose = np.eye(4)
        >>> pose[:3, 3] = [0.5, 0.0, 0.25]
        >>> ros_pose(pose, "world")
        {'frame_id': 'world', 'position': [0.5, 0.0, 0.25], 'orientation_xyzw': [0.0, 0.0, 0.0, 1.0]}
    """
    from scipy.spatial.transform import Rotation

    from useek.geometry.validation import as_transform

    T = as_transform(pose)
    return {"frame_id": str(frame_id), "position": T[:3, 3].tolist(), "orientation_xyzw": Rotation.from_matrix(T[:3, :3]).as_quat().tolist()}


__all__ = ["ros_pose"]
