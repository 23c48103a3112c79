"""The closed-loop place on a real robot: frames of the object in the hand, the joint state they
were taken at, the demo and the target -> the corrected place pose (world frame).

Held frames + joint state -> the held object's cloud with the robot filtered out
(:func:`useek.perception.in_hand.held_object_cloud`) -> keypoints -> its task frame now; the hand's
pose by forward kinematics of the robot's URDF; the target's task frame from its own frames or
cloud; then ``place = target_frame @ inv(frame_now) @ hand_now``
(:func:`useek.manipulation.correction.corrected_place`). The simulator's closed loop runs the same
in-hand perception and the same correction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from useek.perception.grasp import GraspDemo, load_demo, pose_view_html, prepare_transfer
from useek.perception.in_hand import InHandSettings, held_object_cloud
from useek.perception.ros2_bag import BagSelection
from useek.perception.segmentation import SceneCloud, SceneSettings
from useek.robot.state import JointState
from useek.robot.urdf import RobotModel


@dataclass
class PlaceResult:
    """The corrected place and what it came from (world frame)."""

    keypoints: np.ndarray  # (K, 3) every channel, on the held object
    semantic_keypoints: dict[int, np.ndarray]
    frame: np.ndarray  # the held object's task frame now
    hand: np.ndarray  # world_T_hand at the joint state
    target_frame: np.ndarray
    place: np.ndarray  # world_T_hand that puts the object's frame on the target frame
    pre_place: np.ndarray  # the place raised by the clearance (the straight descent starts there)
    held: SceneCloud
    target_points: np.ndarray
    seconds: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        from useek.robot.poses import ros_pose

        return {
            "keypoints": self.keypoints.tolist(),
            "semantic_keypoints": {str(k): v.tolist() for k, v in self.semantic_keypoints.items()},
            "object_frame": self.frame.tolist(),
            "hand_pose": self.hand.tolist(),
            "hand_T_object_frame": (np.linalg.inv(self.hand) @ self.frame).tolist(),
            "target_frame": self.target_frame.tolist(),
            "place_pose": self.place.tolist(),
            "pre_place_pose": self.pre_place.tolist(),
            "place_pose_ros": ros_pose(self.place, "world"),
            "pre_place_pose_ros": ros_pose(self.pre_place, "world"),
            "held": self.held.report(),
            "seconds": dict(self.seconds),
        }


def _cloud_of(target: str | Path | np.ndarray, settings: SceneSettings | None, use_masks: bool) -> np.ndarray:
    """The target's points: an array, a cloud file, or a frames folder cut by the scene path."""
    if isinstance(target, np.ndarray):
        return np.asarray(target, dtype=np.float64)
    path = Path(target)
    from useek.perception.ros2_bag import is_ros2_bag

    if path.is_dir() or is_ros2_bag(path):
        from useek.perception.segmentation import scene_to_cloud
        from useek.perception.sources import read_scene

        return np.asarray(scene_to_cloud(read_scene(path), settings, use_masks=use_masks).points, dtype=np.float64)
    from useek.data.cloud_io import read_cloud

    return np.asarray(read_cloud(path), dtype=np.float64)


def place_from_frames(
    held_frames: str | Path,
    joint_state: str | Path | JointState,
    model: str,
    rule: str,
    demo: str | Path | GraspDemo,
    target: str | Path | np.ndarray,
    robot: str | Path | RobotModel | None = None,
    hand_link: str | None = None,
    in_hand: InHandSettings | None = None,
    target_settings: SceneSettings | None = None,
    use_masks: bool = True,
    n_points: int = 2048,
    place_clearance: float = 0.10,
    bag: BagSelection | None = None,
) -> PlaceResult:
    """The corrected place pose (see the module docstring). ``robot``: a URDF path or model
    (default: the Panda of ``pybullet_data``, hand link ``panda_grasptarget``); ``joint_state``:
    a joint state file (:mod:`useek.robot.state`) or object; ``held_frames``: a frames folder or
    a ROS 2 bag read with ``bag``; ``target``: a frames folder or bag (cut by the scene path with
    ``target_settings``), a cloud file or an array (world frame).

    Raises:
        ValueError: bad frames, joint state, demo, model, rule or URDF; no object near the hand;
            or a frame that cannot be built from the keypoints.
        FileNotFoundError: a missing file.
    """
    from useek.perception.sources import read_scene
    from useek.robot.panda import GRASP_LINK, panda_model
    from useek.robot.state import read_joint_state
    from useek.robot.urdf import load_urdf
    from useek.manipulation.correction import corrected_place
    from useek.geometry.transforms import make_transform

    if not place_clearance >= 0:
        raise ValueError(f"place_clearance must be >= 0, got {place_clearance}")
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    model_of_robot = panda_model() if robot is None else (robot if isinstance(robot, RobotModel) else load_urdf(robot))
    link = hand_link or GRASP_LINK
    state = joint_state if isinstance(joint_state, JointState) else read_joint_state(joint_state, model_of_robot)
    the_demo = demo if isinstance(demo, GraspDemo) else load_demo(demo, target_settings, use_masks)
    transfer = prepare_transfer(model, rule, the_demo, n_points)
    seconds["load"] = time.perf_counter() - start

    t = time.perf_counter()
    held, hand = held_object_cloud(read_scene(held_frames, bag), model_of_robot, state, link, in_hand, use_masks=use_masks)
    seconds["held_object_cloud"] = time.perf_counter() - t
    t = time.perf_counter()
    cloud = transfer.reduce(held.points)
    keypoints = np.asarray(transfer.detector.detect(cloud).xyz, dtype=np.float64)
    frame = transfer.imitation.object_frame(cloud, transfer.source)
    target_points = transfer.reduce(_cloud_of(target, target_settings, use_masks))
    target_frame = transfer.imitation.object_frame(target_points, transfer.source)
    seconds["keypoints_and_frames"] = time.perf_counter() - t
    place = corrected_place(target_frame, frame, hand)
    pre_place = make_transform(place[:3, :3], place[:3, 3] + [0.0, 0.0, place_clearance])
    seconds["total"] = time.perf_counter() - start
    return PlaceResult(keypoints, transfer.source.semantic_keypoints(cloud), frame, hand, target_frame, place, pre_place, held, target_points, seconds)


def place_html(result: PlaceResult, path: Path, title: str = "", offline: bool = False) -> Path:
    """An interactive view: the held object's cloud and keypoints, its frame now and the target
    frame, the target cloud, and the gripper now and at the corrected place (``offline``: see
    :func:`~useek.perception.grasp.pose_view_html`)."""
    clouds = {"held object": (np.asarray(result.held.points), "steelblue"), "target": (result.target_points, "orange")}
    if result.held.fused is not None:
        clouds = {"fused (robot included)": (np.asarray(result.held.fused), "lightgray"), **clouds}
    frames = {"object frame now": result.frame, "target frame": result.target_frame}
    return pose_view_html(path, title, clouds, result.keypoints, frames, {"gripper now": result.hand, "gripper at the place": result.place}, offline=offline)


__all__ = ["PlaceResult", "place_from_frames", "place_html"]
