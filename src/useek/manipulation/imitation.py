"""One-shot imitation: transfer one demonstrated grasp to new objects through their task frames.

From a demo (the object's cloud and the gripper pose that grasped it) the object-to-gripper
transform ``object_T_gripper = inv(demo_frame) @ demo_gripper`` is stored. For a new object in
any pose, the pick pose is ``frame @ object_T_gripper``; for a target cloud, the place pose is
``target_frame @ inv(frame) @ executed_pick`` (the object is assumed to stay rigidly in the
hand), which is ``target_frame @ object_T_gripper`` when the nominal pick was executed. Pure
pose algebra: keypoints come from a :class:`KeypointSource`, never from a simulator.

:class:`GraspTransfer` is the one implementation of this algebra: :class:`OneShotImitation`
(keypoint task frames) and every simulator method (``useek.sim.methods``: keypoint frames,
registration, descriptor fields) go through it.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from useek.geometry.transforms import invert_transform, make_transform
from useek.geometry.validation import as_cloud, as_transform
from useek.manipulation.frames import FrameError, FrameRule, fit_origin, nearer_demo_turn, task_frame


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


@dataclass(frozen=True)
class GraspTransfer:
    """The demo grasp relative to the demo object's frame, carried to new frames.

    Attributes:
        demo_frame: the demo object's frame (a task frame, or the identity for methods that
            register the demo object onto new observations).
        demo_gripper: the demo gripper pose, in the same (world) frame.
    """

    demo_frame: np.ndarray
    demo_gripper: np.ndarray

    @property
    def object_T_gripper(self) -> np.ndarray:
        """The demo grasp in the demo object's frame."""
        return invert_transform(as_transform(self.demo_frame, name="demo frame")) @ as_transform(self.demo_gripper, name="demo gripper pose")

    def pick(self, frame: np.ndarray) -> np.ndarray:
        """The gripper pose that does to the object of ``frame`` what the demo did."""
        return as_transform(frame, name="object frame") @ self.object_T_gripper

    @staticmethod
    def place(target_frame: np.ndarray, frame: np.ndarray, executed_pick: np.ndarray) -> np.ndarray:
        """The gripper pose that moves an object grasped at ``executed_pick`` (its frame was
        ``frame`` then) so that its frame becomes ``target_frame``."""
        return as_transform(target_frame, name="target frame") @ invert_transform(as_transform(frame, name="object frame")) @ as_transform(executed_pick, name="executed pick")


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
    transfer: GraspTransfer = field(init=False)

    def __post_init__(self) -> None:
        kp = self.demo_source.semantic_keypoints(self.demo.points)
        if self.rule.origin.kind == "grasp_on_axis":
            self.origin_fraction = fit_origin(self.rule, kp, self.demo.gripper_pose[:3, 3])
        self.transfer = GraspTransfer(task_frame(self.rule, kp, self.demo.points, self.origin_fraction), self.demo.gripper_pose)

    @property
    def demo_frame(self) -> np.ndarray:
        """The demo object's task frame."""
        return self.transfer.demo_frame

    @property
    def object_T_gripper(self) -> np.ndarray:
        """The demo grasp in the demo object's task frame."""
        return self.transfer.object_T_gripper

    def object_frame(self, points: np.ndarray, source: KeypointSource) -> np.ndarray:
        """The task frame of a new cloud, with keypoints from ``source``; with the rule's
        ``half_turn_check``, the frame or its half turn about the primary axis, whichever puts
        the cloud nearer the demo cloud (:func:`~useek.manipulation.frames.nearer_demo_turn`)."""
        P = as_cloud(points, min_points=8)
        frame = task_frame(self.rule, source.semantic_keypoints(P), P, self.origin_fraction)
        if self.rule.half_turn_check:
            frame = nearer_demo_turn(frame, P, self.demo_frame, self.demo.points, self.rule.primary.axis)
        return frame

    def _timed(self, points: np.ndarray, source: KeypointSource) -> tuple[np.ndarray, float]:
        start = time.perf_counter()
        frame = self.object_frame(points, source)
        return frame, time.perf_counter() - start

    def pick_pose(self, points: np.ndarray, source: KeypointSource) -> TransferredPose:
        """The gripper pose that grasps the object of ``points`` like the demo did."""
        frame, seconds = self._timed(points, source)
        return TransferredPose(self.transfer.pick(frame), frame, seconds)

    def place_pose(self, target_points: np.ndarray, source: KeypointSource, executed: TransferredPose | None = None) -> TransferredPose:
        """The gripper pose that puts a held object at the frame of ``target_points``.
        ``executed``: the pick that was actually executed (its ``pose`` and ``frame``), when it
        differs from the nominal :meth:`pick_pose` (a half-turn twin or a perturbed grasp)."""
        frame, seconds = self._timed(target_points, source)
        if executed is None:
            return TransferredPose(self.transfer.pick(frame), frame, seconds)
        return TransferredPose(GraspTransfer.place(frame, executed.frame, executed.pose), frame, seconds)


__all__ = ["Demo", "DetectorKeypoints", "FixedKeypoints", "GraspTransfer", "KeypointSource", "OneShotImitation", "TransferredPose", "approach_pose"]
