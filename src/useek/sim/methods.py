"""Grasp-transfer methods run in the simulator, registered by name: keypoint frames (``useek``,
``oracle``), the keypoint fit (``useek-fit``), registration (``icp``) and Neural Descriptor
Fields (``ndf``, ``ndf-object``, ``ndf-place-demo``).

Every method turns a newly observed cloud into an object "frame". For keypoint methods the frame
is the task frame; for ICP, useek-fit and NDF it is the motion of the demo object onto the
observed one (demo frame = identity). The pick and the place go through the one transfer of
:class:`useek.manipulation.imitation.GraspTransfer`: pick ``frame @ inv(demo_frame) @
demo_gripper``, place ``target_frame @ inv(frame) @ executed_pick``. NDF finds its frames by
matching the descriptors of query points around the demo gripper (``ndf-object``: of the demo
object's own points, with a separate gripper search for the pick; ``ndf-place-demo``: the target
cloud's against a second demo view, the demo object shown at a place pose). A method's
``target_frame`` is the frame of the target cloud; it is ``frame`` for every method but
``ndf-place-demo``.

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

    def target_frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        """``frame`` of the target cloud: the object frame the place brings the object to
        (optional: :func:`target_frame_of` uses ``frame`` for a method without it)."""
        ...

    def pick(self, cloud: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """``(gripper pose on cloud, seconds of inference beyond the frame's)``."""
        ...


@dataclass(frozen=True)
class MethodDemo:
    """The one demonstration a method is built from (world frame): the camera cloud of the demo
    object, the demo gripper pose and the demo object's ground-truth keypoints (the oracle reads
    them; ``useek`` names its channels with them once, as a person looking at the demo would).
    ``place_cloud`` and ``place_gripper``: the camera cloud of the demo object put at the task's
    demo place pose, and the demo gripper carried there with it (read by ``ndf-place-demo``
    only; see :func:`needs_place_demo`)."""

    rule: FrameRule
    cloud: np.ndarray
    gripper: np.ndarray
    truth: dict[int, np.ndarray]
    model: str | None = None
    ndf_settings: tuple[float, ...] | None = None
    place_cloud: np.ndarray | None = None
    place_gripper: np.ndarray | None = None


class FramePick:
    """The pick of frame methods: the demo grasp carried along by the object frame (their target
    frame is ``frame`` of the target cloud, through :func:`target_frame_of`)."""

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

    def _source(self, truth: dict[int, np.ndarray]):
        return self.detector_source if self.detector_source is not None else FixedKeypoints(truth)

    def frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        start = time.perf_counter()
        frame = self.imitation.object_frame(cloud, self._source(truth))
        return frame, time.perf_counter() - start

    @property
    def roll_axis(self) -> str | None:
        """The frame axis about which a half turn is also a grasp candidate (the rule's
        ``roll_candidates``: its primary axis), or None."""
        rule = self.imitation.rule
        return rule.primary.axis if rule.roll_candidates else None

    def keypoints(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> dict[int, np.ndarray]:
        """The semantic keypoints the frame is built from (the oracle's: ``truth``)."""
        return self._source(truth).semantic_keypoints(np.asarray(cloud, dtype=np.float64))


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
      searches per episode instead of two.
    - ``ndf-place-demo`` (``place`` set): as ``ndf`` on the observed cloud, but the target cloud
      is matched against a place demonstration: the box around the demo gripper carried with
      the demo object to a place pose, its descriptors encoded on the cameras' view of the demo
      object there. As in the original NDF, whose demonstrations are picks and places, the
      place is learned from the demo object placed, so a target cloud is matched against a view
      of the same kind (the found place grasp ``P`` gives the target frame ``P @ inv(demo
      gripper)``: the place puts the executed pick at ``P``). Two searches per episode."""

    finder: NDFPoseFinder
    grasp: QueryCloud
    demo_object: QueryCloud | None = None
    name: str = "ndf"
    place: QueryCloud | None = None

    @property
    def frame_query(self) -> QueryCloud:
        """The query cloud whose match gives the frame."""
        return self.grasp if self.demo_object is None else self.demo_object

    def frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        query = self.frame_query
        pose, _, seconds = self.finder.find(cloud, query)
        return pose @ invert_transform(query.reference), seconds

    def target_frame(self, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
        """The target cloud's frame; with a place demo, the place grasp's match times the inverse
        demo grasp (the frame the demo object would have if its grasp sat there)."""
        if self.place is None:
            return self.frame(cloud, truth)
        pose, _, seconds = self.finder.find(cloud, self.place)
        return pose @ invert_transform(self.grasp.reference), seconds

    def pick(self, cloud: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """The grasp on ``cloud``; ``frame`` must be this method's frame of the same cloud."""
        if self.demo_object is None:  # the frame's search was the gripper's: no second search
            return frame @ self.grasp.reference, 0.0
        pose, _, seconds = self.finder.find(cloud, self.grasp)
        return pose, seconds


def target_frame_of(method: FrameMethod, cloud: np.ndarray, truth: dict[int, np.ndarray]) -> tuple[np.ndarray, float]:
    """``method.target_frame(cloud, truth)``, or ``method.frame`` for a registered method that
    has no ``target_frame`` (it finds the target's frame as it finds the observed cloud's)."""
    find = getattr(method, "target_frame", None)
    return find(cloud, truth) if find is not None else method.frame(cloud, truth)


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
NDF_METHODS: dict[str, str] = {"ndf": "grasp", "ndf-object": "object", "ndf-place-demo": "grasp"}
#: The methods that learn the place from the demo object shown at a place pose.
PLACE_DEMO_METHODS: tuple[str, ...] = ("ndf-place-demo",)


def needs_ndf_run(method: str) -> bool:
    """Whether ``method`` is an NDF method (its model is an NDF run, not a student)."""
    return method in NDF_METHODS


def needs_place_demo(method: str) -> bool:
    """Whether ``method`` reads a place demonstration (``MethodDemo.place_cloud`` and
    ``place_gripper``): the episode then also shows it the demo object at the place pose."""
    return method in PLACE_DEMO_METHODS


def _build_ndf(demo: MethodDemo, name: str) -> FrameMethod:
    from useek.baselines.ndf.pose import NDFPoseFinder, NDFPoseSettings

    if demo.model is None:
        raise ValueError(f"method {name!r} needs --model NDF_RUN (train one with `useek ndf train`)")
    finder = NDFPoseFinder.from_run(demo.model, NDFPoseSettings.from_values(demo.ndf_settings), demo.rule.category)
    cloud = np.asarray(demo.cloud, dtype=np.float64)
    grasp = finder.encode_gripper(cloud, np.asarray(demo.gripper, dtype=np.float64))
    demo_object = finder.encode_object(cloud) if NDF_METHODS[name] == "object" else None
    place = None
    if needs_place_demo(name):
        if demo.place_cloud is None or demo.place_gripper is None:
            raise ValueError(f"method {name!r} needs a place demonstration (MethodDemo.place_cloud and place_gripper)")
        place = finder.encode_gripper(np.asarray(demo.place_cloud, dtype=np.float64), np.asarray(demo.place_gripper, dtype=np.float64))
    return NDFFrameMethod(finder, grasp, demo_object, name, place)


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
    place: tuple[np.ndarray, np.ndarray] | None = None,
) -> FrameMethod:
    """The method registered as ``name``, built for one demo (``model``: a student name or run
    for ``useek``/``useek-fit``, the NDF run for the NDF methods; ``ndf_settings``: NDF starts, query
    points, iterations and optionally the query box, read by
    :meth:`~useek.baselines.ndf.pose.NDFPoseSettings.from_values`; default its defaults;
    ``place``: ``(cloud, gripper)`` of the place demonstration, for :func:`needs_place_demo`
    methods).

    Raises:
        ValueError: unknown method name (the message lists the registered ones), or a method
            that needs a model or a place demonstration built without one.
    """
    if name not in _BUILDERS:
        raise ValueError(f"unknown manipulation method {name!r}; known: {', '.join(manipulation_methods())}")
    place_cloud, place_gripper = place if place is not None else (None, None)
    return _BUILDERS[name](MethodDemo(rule, demo_cloud, demo_gripper, demo_truth, model, ndf_settings, place_cloud, place_gripper))


__all__ = [
    "METHODS", "NDF_METHODS", "PLACE_DEMO_METHODS", "FrameMethod", "FramePick", "KeypointFitFrameMethod", "KeypointFrameMethod", "MethodDemo", "NDFFrameMethod",
    "RegistrationFrameMethod", "build_frame_method", "manipulation_methods", "needs_ndf_run", "needs_place_demo", "register_manipulation_method",
    "target_frame_of",
]
