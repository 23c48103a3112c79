"""Grasp-transfer methods run in the simulator: keypoint frames (``useek``, ``oracle``) and the
registration baseline (``icp``).

Every method turns the demo (its observed cloud and gripper pose) and a newly observed cloud into
an object "frame"; the place pose is ``target_frame @ inv(frame) @ pick``. For keypoint methods
the frame is the task frame; for ICP and NDF it is the registration of the demo object onto the
observed one. The pick is ``frame @ inv(demo_frame) @ demo_gripper`` for every method but NDF,
which finds the grasp itself by matching the descriptors of query points around the gripper.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from useek.geometry.transforms import invert_transform
from useek.manipulation.frames import FrameRule
from useek.manipulation.imitation import Demo, DetectorKeypoints, FixedKeypoints, OneShotImitation

if TYPE_CHECKING:
    from useek.baselines.ndf.pose import NDFPoseFinder, QueryCloud  # noqa: F401 (annotations)

METHODS = ("useek", "useek-fit", "oracle", "icp", "ndf")
#: useek-fit: inlier distance of the keypoint fit, as a fraction of the demo cloud's diagonal
FIT_INLIER_FRACTION = 0.1


class FrameMethod(Protocol):
    """What an episode needs of a method."""

    name: str

    def demo_frame(self) -> np.ndarray: ...

    def frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        """``(object frame, seconds of inference)``; ``truth`` (ground-truth keypoints) is read
        by the oracle only."""
        ...

    def pick(self, cloud: np.ndarray, frame: np.ndarray, demo_gripper: np.ndarray) -> tuple[np.ndarray, float]:
        """``(gripper pose on cloud, seconds of inference beyond the frame's)``."""
        ...


class FramePick:
    """The pick of frame methods: the demo grasp carried along by the object frame."""

    def pick(self, cloud: np.ndarray, frame: np.ndarray, demo_gripper: np.ndarray) -> tuple[np.ndarray, float]:
        return transfer(self, frame, demo_gripper), 0.0  # type: ignore[arg-type]


@dataclass
class KeypointFrameMethod(FramePick):
    """Task frames from keypoints: the shipped student (``useek``) or the ground truth (``oracle``)."""

    name: str
    imitation: OneShotImitation
    detector_source: DetectorKeypoints | None = None

    def demo_frame(self) -> np.ndarray:
        return self.imitation.demo_frame

    def frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        source = self.detector_source if self.detector_source is not None else FixedKeypoints(truth)
        start = time.perf_counter()
        frame = self.imitation.object_frame(cloud, source)
        return frame, time.perf_counter() - start


@dataclass
class KeypointFitFrameMethod(FramePick):
    """USEEK keypoints registered rigidly (``useek-fit``): the object's "frame" is the robust
    rigid fit (:func:`~useek.geometry.transforms.robust_rigid_fit`) of the demo's detected
    keypoints onto the new cloud's, channel to channel, over all channels; demo frame =
    identity. Unlike a frame rule it needs no semantic naming and averages over every channel;
    it needs at least three channels that are not collinear (not the knife's)."""

    detector: object
    demo_keypoints: np.ndarray
    inlier_distance: float
    name: str = "useek-fit"

    def demo_frame(self) -> np.ndarray:
        return np.eye(4)

    def frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        from useek.geometry.transforms import robust_rigid_fit

        start = time.perf_counter()
        keypoints = np.asarray(self.detector.detect(cloud).xyz, dtype=np.float64)  # type: ignore[attr-defined]
        T, _ = robust_rigid_fit(self.demo_keypoints, keypoints, self.inlier_distance)
        return T, time.perf_counter() - start


@dataclass
class RegistrationFrameMethod(FramePick):
    """The ICP baseline: RANSAC + ICP of the demo cloud onto the observed cloud."""

    demo_cloud: np.ndarray
    name: str = "icp"

    def demo_frame(self) -> np.ndarray:
        return np.eye(4)

    def frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        from useek.baselines.registration import register

        start = time.perf_counter()
        T = register(self.demo_cloud, cloud).transform
        return T, time.perf_counter() - start


@dataclass
class NDFFrameMethod:
    """Neural Descriptor Fields. The pick is the demo grasp found on the new cloud by matching the
    descriptors of query points around the gripper; the frame (for the place) is the demo object's
    pose found the same way from query points on the demo object (demo frame = identity)."""

    finder: NDFPoseFinder
    grasp: QueryCloud
    demo_object: QueryCloud
    name: str = "ndf"

    def demo_frame(self) -> np.ndarray:
        return np.eye(4)

    def frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        pose, _, seconds = self.finder.find(cloud, self.demo_object)
        return pose @ invert_transform(self.demo_object.reference), seconds

    def pick(self, cloud: np.ndarray, frame: np.ndarray, demo_gripper: np.ndarray) -> tuple[np.ndarray, float]:
        pose, _, seconds = self.finder.find(cloud, self.grasp)
        return pose, seconds


def build_frame_method(
    name: str,
    rule: FrameRule,
    demo_cloud: np.ndarray,
    demo_gripper: np.ndarray,
    demo_truth: dict[int, np.ndarray],
    model: str | None = None,
    ndf_settings: tuple[int, int, int] | None = None,
) -> FrameMethod:
    """The method called ``name`` for one demo (``ndf_settings``: NDF starts, query points and
    iterations; default :class:`~useek.baselines.ndf.pose.NDFPoseSettings`).

    Raises:
        ValueError: unknown method name.
    """
    if name == "icp":
        return RegistrationFrameMethod(np.asarray(demo_cloud, dtype=np.float64))
    if name == "ndf":
        from useek.baselines.ndf.pose import NDFPoseFinder, NDFPoseSettings
        from useek.baselines.ndf.training import load_ndf

        if model is None:
            raise ValueError("method 'ndf' needs --model NDF_RUN (train one with `useek ndf train`)")
        net, _ = load_ndf(model, rule.category)
        settings = NDFPoseSettings() if ndf_settings is None else NDFPoseSettings(*[int(v) for v in ndf_settings])
        finder = NDFPoseFinder(net, settings)
        demo = np.asarray(demo_cloud, dtype=np.float64)
        return NDFFrameMethod(finder, finder.encode_gripper(demo, np.asarray(demo_gripper, dtype=np.float64)), finder.encode_object(demo))
    if name == "oracle":
        return KeypointFrameMethod("oracle", OneShotImitation(rule, Demo(demo_cloud, demo_gripper), FixedKeypoints(demo_truth)))
    if name == "useek-fit":
        from useek.detector import Detector

        detector = Detector.load(model or rule.category, category=rule.category)
        demo = np.asarray(demo_cloud, dtype=np.float64)
        diagonal = float(np.linalg.norm(demo.max(axis=0) - demo.min(axis=0)))
        return KeypointFitFrameMethod(detector, np.asarray(detector.detect(demo).xyz, dtype=np.float64), FIT_INLIER_FRACTION * diagonal)
    if name == "useek":
        from useek.detector import Detector

        detector = Detector.load(model or rule.category, category=rule.category)
        source = DetectorKeypoints.name_channels(detector, demo_cloud, demo_truth, rule.required_ids)
        return KeypointFrameMethod("useek", OneShotImitation(rule, Demo(demo_cloud, demo_gripper), source), source)
    raise ValueError(f"unknown manipulation method {name!r}; known: {', '.join(METHODS)}")


def transfer(method: FrameMethod, frame: np.ndarray, demo_gripper: np.ndarray) -> np.ndarray:
    """The gripper pose that does to the object of ``frame`` what the demo did."""
    return frame @ invert_transform(method.demo_frame()) @ demo_gripper


__all__ = ["METHODS", "FrameMethod", "FramePick", "KeypointFitFrameMethod", "KeypointFrameMethod", "NDFFrameMethod", "RegistrationFrameMethod", "build_frame_method", "transfer"]
