"""The held object's cloud from depth frames and the robot's joint state: what a robot sees of
the object in its hand once it has lifted it, with its own arm and hand taken out.

Frames -> fused world points -> a box about the hand -> the robot self-filter
(:mod:`useek.perception.self_filter`: the URDF's collision parts posed by the joint state,
inflated by a margin) -> support plane and clusters (:func:`scene_to_cloud`) -> the cluster
nearest the hand's grasp point. With masks on every camera (the simulator's segmentation
buffer), the mask pixels minus the robot are the object. No simulator is involved: the
simulator's closed loop and ``useek place`` on a real robot call this same function.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from useek.checks import check_fields
from useek.perception.frames import CameraFrame
from useek.perception.segmentation import SceneCloud, SceneSettings, scene_to_cloud
from useek.perception.self_filter import SELF_FILTER_MARGIN, robot_points
from useek.robot.state import JointState
from useek.robot.urdf import RobotModel


@dataclass(frozen=True)
class InHandSettings:
    """How the held object is cut out of the frames.

    Attributes:
        margin: inflation (m) of the robot's collision parts in the self-filter.
        reach: half-side (m) of the box about the hand's grasp point that holds the object
            (larger than the object's extent from the grasp).
        scene: the clustering settings (its box is replaced by the hand's, clipped to it, and
            its selection by the point nearest the grasp). No support plane is looked for by
            default: the held object stands on nothing, a flat face of its own (a guitar's body)
            could pass for a plane, and the cluster nearest the hand leaves the table out anyway.
    """

    margin: float = SELF_FILTER_MARGIN
    reach: float = 0.45
    scene: SceneSettings = SceneSettings(support_plane=False)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.margin < 0 or not self.reach > 0:
            raise ValueError(f"in-hand settings need margin >= 0 and reach > 0, got {self.margin} and {self.reach}")


def held_object_cloud(
    frames: Sequence[CameraFrame], robot: RobotModel, state: JointState, hand_link: str, settings: InHandSettings | None = None, use_masks: bool = True,
    filter_robot: bool = True,
) -> tuple[SceneCloud, np.ndarray]:
    """``(the held object's cloud, world_T_hand)`` from ``frames`` taken at joint ``state``;
    the hand is the pose of ``hand_link`` (the grasp frame, between the fingers).
    ``filter_robot=False`` skips the self-filter (for views with no robot in them).

    Raises:
        SceneError: nothing left once the robot is filtered out, or no cluster near the hand.
        ValueError: a joint state that does not fit ``robot``, or an unknown ``hand_link``.
    """
    s = settings or InHandSettings()
    hand = robot.link_pose(hand_link, state.positions, state.base)
    grasp = hand[:3, 3]
    lo = np.maximum(grasp - s.reach, s.scene.box_min)
    hi = np.minimum(grasp + s.reach, s.scene.box_max)
    if not (lo < hi).all():
        lo, hi = grasp - s.reach, grasp + s.reach  # the hand is outside the workspace box: keep the hand's own box
    scene = replace(s.scene, box_min=tuple(lo.tolist()), box_max=tuple(hi.tolist()), select="nearest", near=tuple(grasp.tolist()))

    def on_robot(points: np.ndarray) -> np.ndarray:
        return robot_points(points, robot, state.positions, s.margin, state.base)

    return scene_to_cloud(frames, scene, use_masks=use_masks, exclude=on_robot if filter_robot else None), hand


__all__ = ["InHandSettings", "held_object_cloud"]
