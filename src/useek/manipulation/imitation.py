"""One-shot imitation: transfer one demonstrated grasp to new objects through their task frames.

From a demo (the object's cloud and the gripper pose that grasped it) the object-to-gripper
transform ``object_T_gripper = inv(demo_frame) @ demo_gripper`` is stored. For a new object in
any pose, the pick pose is ``frame @ object_T_gripper``; for a target cloud, the place pose is
``target_frame @ object_T_gripper`` (the object is assumed to stay rigidly in the hand). Pure
pose algebra: keypoints come from a :class:`KeypointSource`, never from a simulator.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from useek.geometry.transforms import invert_transform, make_transform
from useek.geometry.validation import as_cloud, as_transform
from useek.manipulation.frames import FrameError, FrameRule, fit_origin, task_frame


@runtime_checkable
class KeypointSource(Protocol):
    """Semantic keypoints of a cloud: ``{semantic id: (3,) position}`` in the cloud's frame."""

    name: str

    def semantic_keypoints(self, points: np.ndarray) -> dict[int, np.ndarray]: ...


@dataclass
class FixedKeypoints:
    """Keypoints known in advance (the oracle: ground truth moved with the object)."""

    keypoints: Mapping[int, np.ndarray]
    name: str = "oracle"

    def semantic_keypoints(self, points: np.ndarray) -> dict[int, np.ndarray]:
        return {int(k): np.asarray(v, dtype=np.float64) for k, v in self.keypoints.items()}


@dataclass
class DetectorKeypoints:
    """A keypoint detector (any object with ``detect(points) -> (K, 3)`` or ``.xyz``) whose
    channels were named once, on the demo object (see :meth:`name_channels`)."""

    detector: object
    channel_of: dict[int, int]  # semantic id -> channel
    name: str = "useek"

    def _detect(self, points: np.ndarray) -> np.ndarray:
        out = self.detector.detect(points)  # type: ignore[attr-defined]
        return np.asarray(getattr(out, "xyz", out), dtype=np.float64)

    def semantic_keypoints(self, points: np.ndarray) -> dict[int, np.ndarray]:
        kp = self._detect(points)
        return {sid: kp[ch] for sid, ch in self.channel_of.items()}

    @classmethod
    def name_channels(
        cls, detector: object, demo_points: np.ndarray, demo_annotation: Mapping[int, np.ndarray], ids: Sequence[int], name: str = "useek"
    ) -> DetectorKeypoints:
        """Name the detector's channels on the demo: each semantic id in ``ids`` gets the
        channel whose demo keypoint is nearest its annotated position (a one-to-one assignment,
        the automated version of a person looking once at the demo's keypoints).

        Raises:
            FrameError: fewer channels than ids, or an id missing from the annotation.
        """
        from scipy.optimize import linear_sum_assignment

        probe = cls(detector, {}, name)
        kp = probe._detect(demo_points)
        ids = [int(i) for i in ids]
        missing = [i for i in ids if i not in demo_annotation]
        if missing:
            raise FrameError(f"the demo annotation lacks semantic ids {missing}")
        if len(ids) > kp.shape[0]:
            raise FrameError(f"the detector has {kp.shape[0]} channels, the frame rule needs {len(ids)} keypoints")
        target = np.stack([np.asarray(demo_annotation[i], dtype=np.float64) for i in ids])
        cost = np.linalg.norm(target[:, None, :] - kp[None, :, :], axis=-1)
        rows, cols = linear_sum_assignment(cost)
        return cls(detector, {ids[r]: int(c) for r, c in zip(rows, cols)}, name)


def approach_pose(grasp_pose: np.ndarray, distance: float = 0.10, axis: int = 2) -> np.ndarray:
    """The pre-grasp pose: ``grasp_pose`` backed off by ``distance`` along its own ``axis``
    (the Panda hand approaches along +z)."""
    offset = np.zeros(3)
    offset[axis] = -float(distance)
    return as_transform(grasp_pose) @ make_transform(None, offset)


@dataclass
class Demo:
    """One demonstration: the object's cloud (world frame) and the gripper pose that grasped it."""

    points: np.ndarray
    gripper_pose: np.ndarray

    def __post_init__(self) -> None:
        self.points = as_cloud(self.points, name="demo points", min_points=8)
        self.gripper_pose = as_transform(self.gripper_pose, name="demo gripper pose")


@dataclass
class TransferredPose:
    """A pose computed for a new cloud, with the object frame it came from and the time taken
    (keypoint inference plus frame computation)."""

    pose: np.ndarray
    frame: np.ndarray
    seconds: float


@dataclass
class OneShotImitation:
    """The demo's grasp, transferable to new clouds of the category (see the module docstring)."""

    rule: FrameRule
    demo: Demo
    demo_source: KeypointSource
    origin_fraction: float | None = field(init=False, default=None)
    demo_frame: np.ndarray = field(init=False)
    object_T_gripper: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        kp = self.demo_source.semantic_keypoints(self.demo.points)
        if self.rule.origin.kind == "grasp_on_axis":
            self.origin_fraction = fit_origin(self.rule, kp, self.demo.gripper_pose[:3, 3])
        self.demo_frame = task_frame(self.rule, kp, self.demo.points, self.origin_fraction)
        self.object_T_gripper = invert_transform(self.demo_frame) @ self.demo.gripper_pose

    def object_frame(self, points: np.ndarray, source: KeypointSource) -> np.ndarray:
        """The task frame of a new cloud, with keypoints from ``source``."""
        P = as_cloud(points, min_points=8)
        return task_frame(self.rule, source.semantic_keypoints(P), P, self.origin_fraction)

    def _timed(self, points: np.ndarray, source: KeypointSource) -> tuple[np.ndarray, float]:
        start = time.perf_counter()
        frame = self.object_frame(points, source)
        return frame, time.perf_counter() - start

    def pick_pose(self, points: np.ndarray, source: KeypointSource) -> TransferredPose:
        """The gripper pose that grasps the object of ``points`` like the demo did."""
        frame, seconds = self._timed(points, source)
        return TransferredPose(frame @ self.object_T_gripper, frame, seconds)

    def place_pose(self, target_points: np.ndarray, source: KeypointSource) -> TransferredPose:
        """The gripper pose that puts a held object (grasped by :meth:`pick_pose`) at the
        frame of ``target_points``."""
        frame, seconds = self._timed(target_points, source)
        return TransferredPose(frame @ self.object_T_gripper, frame, seconds)


__all__ = ["Demo", "DetectorKeypoints", "FixedKeypoints", "KeypointSource", "OneShotImitation", "TransferredPose", "approach_pose"]
