"""Grasp-transfer methods run in the simulator, registered by name: keypoint frames (``useek``,
``oracle``), the keypoint fit (``useek-fit``), registration (``icp``) and Neural Descriptor
Fields (``ndf``, ``ndf-object``).

Every method turns a newly observed cloud into an object "frame". For keypoint methods the frame
is the task frame; for ICP, useek-fit and NDF it is the motion of the demo object onto the
observed one (demo frame = identity). The pick and the place go through the one transfer of
:class:`useek.manipulation.imitation.GraspTransfer`: pick ``frame @ inv(demo_frame) @
demo_gripper``, place ``target_frame @ inv(frame) @ executed_pick``. NDF finds its frames by
matching the descriptors of query points around the demo gripper (``ndf-object``: of the demo
object's own points, with a separate gripper search for the pick).

A new method is a builder registered with :func:`register_manipulation_method`; it receives the
demo as a :class:`MethodDemo`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, Protocol

import numpy as np

from useek.geometry.transforms import invert_transform
from useek.manipulation.frames import FrameRule
from useek.manipulation.imitation import Demo, DetectorKeypoints, FixedKeypoints, GraspTransfer, OneShotImitation

if TYPE_CHECKING:
    from useek.baselines.ndf.pose import NDFPoseFinder, QueryCloud  # noqa: F401 (annotations)

#: useek-fit: inlier distance of the keypoint fit, as a fraction of the demo cloud's diagonal
FIT_INLIER_FRACTION = 0.1


class FrameMethod(Protocol):
    """What an episode needs of a method."""

    name: str

    def frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        """``(object frame, seconds of inference)``; ``truth`` (ground-truth keypoints) is read
        by the oracle only."""
        ...

    def pick(self, cloud: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """``(gripper pose on cloud, seconds of inference beyond the frame's)``."""
        ...


@dataclass(frozen=True)
class MethodDemo:
    """The one demonstration a method is built from (world frame): the camera cloud of the demo
    object, the demo gripper pose and the demo object's ground-truth keypoints (the oracle reads
    them; ``useek`` names its channels with them once, as a person looking at the demo would)."""

    rule: FrameRule
    cloud: np.ndarray
    gripper: np.ndarray
    truth: dict[int, np.ndarray]
    model: str | None = None
    ndf_settings: tuple[float, ...] | None = None


class FramePick:
    """The pick of frame methods: the demo grasp carried along by the object frame."""

    transfer: GraspTransfer

    def pick(self, cloud: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, float]:
        return self.transfer.pick(frame), 0.0


@dataclass
class KeypointFrameMethod(FramePick):
    """Task frames from keypoints: the shipped student (``useek``) or the ground truth
    (``oracle``), through the documented :class:`OneShotImitation`."""

    name: str
    imitation: OneShotImitation
    detector_source: DetectorKeypoints | None = None

    @property
    def transfer(self) -> GraspTransfer:  # type: ignore[override]
        return self.imitation.transfer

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
    transfer: GraspTransfer
    name: str = "useek-fit"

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
    transfer: GraspTransfer
    name: str = "icp"

    def frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        from useek.baselines.registration import register

        start = time.perf_counter()
        T = register(self.demo_cloud, cloud).transform
        return T, time.perf_counter() - start


@dataclass
class NDFFrameMethod:
    """Neural Descriptor Fields. The frame of a cloud is the demo object's motion onto it, found by
    matching the descriptors of one query cloud (demo frame = identity).

    - ``ndf``: the query is the box around the demo gripper, for the pick and the place alike.
      The pose found on the observed cloud is the grasp (``pick`` reuses that search), and the
      pose found on the target cloud is where the same grasp sits there. So the place carries
      the object by the relation that was matched on both clouds, as the original NDF encodes a
      place by query points at the part that matters.
    - ``ndf-object`` (``demo_object`` set): the frame comes from a second query made of the demo
      object's own points about its centroid, and the pick from its own gripper search: three
      searches per episode instead of two."""

    finder: NDFPoseFinder
    grasp: QueryCloud
    demo_object: QueryCloud | None = None
    name: str = "ndf"

    @property
    def frame_query(self) -> QueryCloud:
        """The query cloud whose match gives the frame."""
        return self.grasp if self.demo_object is None else self.demo_object

    def frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        query = self.frame_query
        pose, _, seconds = self.finder.find(cloud, query)
        return pose @ invert_transform(query.reference), seconds

    def pick(self, cloud: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """The grasp on ``cloud``; ``frame`` must be this method's frame of the same cloud."""
        if self.demo_object is None:  # the frame's search was the gripper's: no second search
            return frame @ self.grasp.reference, 0.0
        pose, _, seconds = self.finder.find(cloud, self.grasp)
        return pose, seconds


MethodBuilder = Callable[[MethodDemo], FrameMethod]
_BUILDERS: dict[str, MethodBuilder] = {}


def register_manipulation_method(name: str) -> Callable[[MethodBuilder], MethodBuilder]:
    """Decorator registering ``builder(demo: MethodDemo) -> FrameMethod`` under ``name``."""

    def deco(builder: MethodBuilder) -> MethodBuilder:
        _BUILDERS[name] = builder
        return builder

    return deco


def manipulation_methods() -> tuple[str, ...]:
    """Names of every registered manipulation method, in registration order."""
    return tuple(_BUILDERS)


def _identity_transfer(demo: MethodDemo) -> GraspTransfer:
    return GraspTransfer(np.eye(4), np.asarray(demo.gripper, dtype=np.float64))


@register_manipulation_method("useek")
def _build_useek(demo: MethodDemo) -> FrameMethod:
    from useek.detector import Detector

    detector = Detector.load(demo.model or demo.rule.category, category=demo.rule.category)
    source = DetectorKeypoints.name_channels(detector, demo.cloud, demo.truth, demo.rule.required_ids)
    return KeypointFrameMethod("useek", OneShotImitation(demo.rule, Demo(demo.cloud, demo.gripper), source), source)


@register_manipulation_method("useek-fit")
def _build_useek_fit(demo: MethodDemo) -> FrameMethod:
    from useek.detector import Detector

    detector = Detector.load(demo.model or demo.rule.category, category=demo.rule.category)
    cloud = np.asarray(demo.cloud, dtype=np.float64)
    diagonal = float(np.linalg.norm(cloud.max(axis=0) - cloud.min(axis=0)))
    keypoints = np.asarray(detector.detect(cloud).xyz, dtype=np.float64)
    return KeypointFitFrameMethod(detector, keypoints, FIT_INLIER_FRACTION * diagonal, _identity_transfer(demo))


@register_manipulation_method("oracle")
def _build_oracle(demo: MethodDemo) -> FrameMethod:
    return KeypointFrameMethod("oracle", OneShotImitation(demo.rule, Demo(demo.cloud, demo.gripper), FixedKeypoints(demo.truth)))


@register_manipulation_method("icp")
def _build_icp(demo: MethodDemo) -> FrameMethod:
    return RegistrationFrameMethod(np.asarray(demo.cloud, dtype=np.float64), _identity_transfer(demo))


#: The NDF methods (each needs a trained NDF run as its model) and the query that gives their frame.
NDF_METHODS: dict[str, str] = {"ndf": "grasp", "ndf-object": "object"}


def needs_ndf_run(method: str) -> bool:
    """Whether ``method`` is an NDF method (its model is an NDF run, not a student)."""
    return method in NDF_METHODS


def _build_ndf(demo: MethodDemo, name: str) -> FrameMethod:
    from useek.baselines.ndf.pose import NDFPoseFinder, NDFPoseSettings

    if demo.model is None:
        raise ValueError(f"method {name!r} needs --model NDF_RUN (train one with `useek ndf train`)")
    finder = NDFPoseFinder.from_run(demo.model, NDFPoseSettings.from_values(demo.ndf_settings), demo.rule.category)
    cloud = np.asarray(demo.cloud, dtype=np.float64)
    grasp = finder.encode_gripper(cloud, np.asarray(demo.gripper, dtype=np.float64))
    demo_object = finder.encode_object(cloud) if NDF_METHODS[name] == "object" else None
    return NDFFrameMethod(finder, grasp, demo_object, name)


for _name in NDF_METHODS:
    register_manipulation_method(_name)(partial(_build_ndf, name=_name))


#: The registered methods (the built-in ones above; the CLI validates names against this).
METHODS = manipulation_methods()


def build_frame_method(
    name: str,
    rule: FrameRule,
    demo_cloud: np.ndarray,
    demo_gripper: np.ndarray,
    demo_truth: dict[int, np.ndarray],
    model: str | None = None,
    ndf_settings: tuple[float, ...] | None = None,
) -> FrameMethod:
    """The method registered as ``name``, built for one demo (``model``: a student name or run
    for ``useek``/``useek-fit``, the NDF run for ``ndf``/``ndf-object``; ``ndf_settings``: NDF starts, query
    points, iterations and optionally the query box, read by
    :meth:`~useek.baselines.ndf.pose.NDFPoseSettings.from_values`; default its defaults).

    Raises:
        ValueError: unknown method name (the message lists the registered ones).
    """
    if name not in _BUILDERS:
        raise ValueError(f"unknown manipulation method {name!r}; known: {', '.join(manipulation_methods())}")
    return _BUILDERS[name](MethodDemo(rule, demo_cloud, demo_gripper, demo_truth, model, ndf_settings))


__all__ = [
    "METHODS", "NDF_METHODS", "FrameMethod", "FramePick", "KeypointFitFrameMethod", "KeypointFrameMethod", "MethodDemo", "NDFFrameMethod",
    "RegistrationFrameMethod", "build_frame_method", "manipulation_methods", "needs_ndf_run", "register_manipulation_method",
]
