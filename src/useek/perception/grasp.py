"""The whole real-camera path in one call: recorded frames -> object cloud (no mask) ->
keypoints -> task frame -> the demo grasp transferred, in the world frame.

A demo file (JSON) holds the one demonstration::

    {"gripper_pose": [[4 x 4]],                 # world_T_gripper that grasped the demo object
     "keypoints": {"0": [x, y, z], ...},        # the demo's semantic keypoints (world), naming the channels
     "frames": "DIR" | "cloud": "FILE",         # the demo object: a frames folder, or a cloud file
     "near": [x, y, z]}                         # optional: pick the demo cluster nearest this point

Paths are relative to the demo file.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from useek.perception.ros2_bag import BagSelection, is_ros2_bag
from useek.perception.segmentation import SceneCloud, SceneSettings, scene_to_cloud


@dataclass
class GraspDemo:
    """One demonstration: the demo object's cloud, the demo gripper pose and the demo keypoints
    (semantic id -> world position) that name the detector's channels."""

    cloud: np.ndarray
    gripper_pose: np.ndarray
    keypoints: dict[int, np.ndarray]


def _point(value: object, where: str) -> np.ndarray:
    """Three finite numbers (a JSON list) as a point, or a ValueError naming ``where``."""
    ok = isinstance(value, list) and len(value) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    if not ok or not np.isfinite(np.asarray(value, dtype=np.float64)).all():
        raise ValueError(f"{where}: expected [x, y, z] (three finite numbers), got {value!r}")
    return np.asarray(value, dtype=np.float64)


def _positive(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (np.isfinite(value) and value > 0):
        raise ValueError(f"{where}: expected a positive number, got {value!r}")
    return float(value)


def _demo_keypoints(value: object, path: Path) -> dict[int, np.ndarray]:
    if not isinstance(value, dict) or not value:
        raise ValueError(f"{path}: keypoints: expected an object semantic id -> [x, y, z], got {type(value).__name__}")
    out = {}
    for key, xyz in value.items():
        if not str(key).lstrip("-").isdigit():
            raise ValueError(f"{path}: keypoints: key {key!r} is not a semantic id (an integer, e.g. \"0\")")
        out[int(key)] = _point(xyz, f"{path}: keypoints[{key!r}]")
    return out


def load_demo(path: str | Path, settings: SceneSettings | None = None, use_masks: bool = True) -> GraspDemo:
    """Read a demo file (see the module docstring); a ``frames`` demo is cut by the scene path
    with ``settings`` and ``use_masks`` as the scene is (its ``near`` point, when given,
    replaces the settings' selection; without one the settings' own selection applies).

    Raises:
        FileNotFoundError: the demo file, or the frames or cloud it names, is missing.
        ValueError: unreadable JSON, a missing or malformed field (named), or a demo cloud that
            cannot be cut.
    """
    from dataclasses import replace

    from useek.data.cloud_io import read_cloud
    from useek.geometry.validation import as_transform
    from useek.io import read_json
    from useek.perception.sources import read_scene

    path = Path(path)
    meta = read_json(path, expect=dict)
    missing = [k for k in ("gripper_pose", "keypoints") if k not in meta]
    if missing or not ("frames" in meta or "cloud" in meta):
        raise ValueError(f"{path}: a demo needs gripper_pose, keypoints and frames or cloud; missing {missing or ['frames or cloud']}")
    for key in ("frames", "cloud"):
        if key in meta and not (isinstance(meta[key], str) and meta[key]):
            raise ValueError(f"{path}: {key}: expected a path (a string), got {meta[key]!r}")
    where = f"{path}: gripper_pose"
    try:
        gripper = as_transform(meta["gripper_pose"], name=where)
    except (TypeError, ValueError) as exc:
        raise ValueError(str(exc) if str(exc).startswith(where) else f"{where}: expected a rigid 4x4 matrix of numbers ({exc})") from None
    keypoints = _demo_keypoints(meta["keypoints"], path)
    if "cloud" in meta:
        cloud = np.asarray(read_cloud(path.parent / meta["cloud"]), dtype=np.float64)
    else:
        s = settings or SceneSettings()
        if meta.get("near") is not None:
            s = replace(s, select="nearest", near=tuple(_point(meta["near"], f"{path}: near").tolist()))
        frames = path.parent / meta["frames"]
        bag = None
        if "bag_depth_scale" in meta and is_ros2_bag(frames):  # the scale a recording wrote its bag's 16UC1 depth in
            bag = BagSelection(depth_scale=_positive(meta["bag_depth_scale"], f"{path}: bag_depth_scale"))
        cloud = scene_to_cloud(read_scene(frames, bag), s, use_masks=use_masks).points.astype(np.float64)
    return GraspDemo(cloud, gripper, keypoints)


@dataclass
class GraspResult:
    """The transferred grasp and what it came from (world frame)."""

    keypoints: np.ndarray  # (K, 3) every channel
    semantic_keypoints: dict[int, np.ndarray]
    frame: np.ndarray  # the object's task frame
    pick: np.ndarray  # world_T_gripper
    pre_grasp: np.ndarray  # the pick backed off along the approach
    scene: SceneCloud
    seconds: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: every pose as a 4x4 ``world_T_frame`` and, for the gripper poses and the
        task frame, as ROS-style ``{frame_id, position, orientation_xyzw}`` too (a
        ``geometry_msgs/PoseStamped`` in the ``world`` frame)."""
        from useek.robot.poses import ros_pose

        return {
            "keypoints": self.keypoints.tolist(),
            "semantic_keypoints": {str(k): v.tolist() for k, v in self.semantic_keypoints.items()},
            "task_frame": self.frame.tolist(),
            "pick_pose": self.pick.tolist(),
            "pre_grasp_pose": self.pre_grasp.tolist(),
            "pick_pose_ros": ros_pose(self.pick, "world"),
            "pre_grasp_pose_ros": ros_pose(self.pre_grasp, "world"),
            "task_frame_ros": ros_pose(self.frame, "world"),
            "scene": self.scene.report(),
            "seconds": dict(self.seconds),
        }


@dataclass
class Transfer:
    """The demo's grasp made transferable: the detector, its channels named on the demo, the
    one-shot imitation built from the demo cloud, and the point budget clouds are reduced to."""

    detector: object
    source: object  # DetectorKeypoints
    imitation: object  # OneShotImitation
    n_points: int

    def reduce(self, points: np.ndarray) -> np.ndarray:
        """``points`` reduced to ``n_points`` by farthest point sampling when larger (float64)."""
        from useek.geometry.sampling import resample_cloud

        P = np.asarray(points, dtype=np.float64)
        return P[resample_cloud(P, self.n_points)] if len(P) > self.n_points else P


def prepare_transfer(model: str, rule: str, demo: GraspDemo, n_points: int = 2048) -> Transfer:
    """Load ``model``, name its channels on the demo and build the one-shot imitation of ``rule``.

    Raises:
        ValueError: unknown model or rule, or a demo from which the frame cannot be built.
    """
    from useek.detector import Detector
    from useek.manipulation.frames import frame_rule
    from useek.manipulation.imitation import Demo, DetectorKeypoints, OneShotImitation

    task_rule = frame_rule(rule)
    detector = Detector.load(model)
    empty = Transfer(detector, None, None, n_points)
    demo_cloud = empty.reduce(demo.cloud)
    source = DetectorKeypoints.name_channels(detector, demo_cloud, demo.keypoints, task_rule.required_ids)
    return Transfer(detector, source, OneShotImitation(task_rule, Demo(demo_cloud, demo.gripper_pose), source), n_points)


def grasp_from_frames(
    frames_dir: str | Path, model: str, rule: str, demo: str | Path | GraspDemo, settings: SceneSettings | None = None,
    use_masks: bool = True, n_points: int = 2048, approach_distance: float = 0.10, bag: BagSelection | None = None,
    live: Sequence[str] | None = None,
) -> GraspResult:
    """Frames (a frames folder, a ROS 2 bag read with ``bag``, a RealSense rig, or live RealSense
    devices ``live`` posed by the rig file ``frames_dir``: :func:`~useek.perception.sources.read_scene`)
    -> object cloud (:func:`scene_to_cloud`) -> keypoints (``model``) -> task frame (frame rule
    ``rule``) -> the ``demo`` grasp transferred to the object.

    Raises:
        ValueError: bad frames (:class:`~useek.perception.frames.FramesError`), a scene with no
            object (:class:`~useek.perception.segmentation.SceneError`), unknown model or rule,
            or a frame that cannot be built from the keypoints.
    """
    from useek.manipulation.imitation import approach_pose
    from useek.perception.sources import read_scene

    seconds: dict[str, float] = {}
    start = time.perf_counter()
    the_demo = demo if isinstance(demo, GraspDemo) else load_demo(demo, settings, use_masks)
    transfer = prepare_transfer(model, rule, the_demo, n_points)
    seconds["load"] = time.perf_counter() - start

    t = time.perf_counter()
    frames = read_scene(frames_dir, bag, live)
    seconds["read_frames"] = time.perf_counter() - t
    t = time.perf_counter()
    scene = scene_to_cloud(frames, settings, use_masks=use_masks)
    seconds["scene_to_cloud"] = time.perf_counter() - t
    t = time.perf_counter()
    cloud = transfer.reduce(scene.points)
    keypoints = np.asarray(transfer.detector.detect(cloud).xyz, dtype=np.float64)
    pick = transfer.imitation.pick_pose(cloud, transfer.source)
    seconds["keypoints_and_frame"] = time.perf_counter() - t
    seconds["total"] = time.perf_counter() - start
    return GraspResult(keypoints, transfer.source.semantic_keypoints(cloud), pick.frame, pick.pose, approach_pose(pick.pose, approach_distance), scene, seconds)


#: A parallel gripper drawn in its own frame: fingers along y (8 cm apart), approach along +z.
GRIPPER_SKETCH = np.array([[0, -0.04, 0], [0, -0.04, -0.05], [0, 0.04, -0.05], [0, 0.04, 0], [np.nan] * 3, [0, 0, -0.05], [0, 0, -0.12]])


#: Points drawn per cloud of an HTML view by default (a seeded subsample beyond it).
HTML_POINTS = 4000


def pose_view_html(
    path: Path, title: str, clouds: dict[str, tuple[np.ndarray, str]], keypoints: np.ndarray, frames: dict[str, np.ndarray], grippers: dict[str, np.ndarray],
    max_points: int = HTML_POINTS, offline: bool = False,
) -> Path:
    """An interactive view (plotly) of clouds (name -> (points, colour)), numbered keypoints
    coloured by channel, frames' axes (name -> 4x4) and gripper poses (name -> 4x4). Each cloud
    is thinned to ``max_points`` (coordinates to 0.1 mm). The page loads plotly.js from its CDN
    (a file under 1 MB); ``offline`` embeds it instead (about 3.5 MB more), for a machine with no
    internet."""
    import plotly.graph_objects as go

    from useek.visualization import channel_colors

    rng = np.random.default_rng(0)
    traces = []
    for name, (points, color) in clouds.items():
        P = np.asarray(points)
        if len(P) > max_points:
            P = P[rng.choice(len(P), max_points, replace=False)]
        P = np.round(P, 4)
        traces.append(go.Scatter3d(x=P[:, 0], y=P[:, 1], z=P[:, 2], mode="markers", marker={"size": 1.5, "color": color}, name=name))
    K = np.asarray(keypoints)
    colors = [f"rgb({int(255 * c[0])},{int(255 * c[1])},{int(255 * c[2])})" for c in channel_colors(len(K))]
    traces.append(go.Scatter3d(x=K[:, 0], y=K[:, 1], z=K[:, 2], mode="markers+text", text=[str(i) for i in range(len(K))], marker={"size": 6, "color": colors}, name="keypoints"))
    for name, T in grippers.items():
        G = GRIPPER_SKETCH @ T[:3, :3].T + T[:3, 3]
        traces.append(go.Scatter3d(x=G[:, 0], y=G[:, 1], z=G[:, 2], mode="lines", line={"width": 8, "color": "black"}, name=name))
    for name, F in frames.items():
        for axis, color in zip(range(3), ("red", "green", "blue")):
            end = F[:3, 3] + 0.08 * F[:3, axis]
            traces.append(go.Scatter3d(x=[F[0, 3], end[0]], y=[F[1, 3], end[1]], z=[F[2, 3], end[2]], mode="lines", line={"width": 6, "color": color}, name=f"{name} {'xyz'[axis]}"))
    fig = go.Figure(traces)
    fig.update_layout(title=title, scene={"aspectmode": "data"})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.write_html(str(path), include_plotlyjs=True if offline else "cdn")
    return path


def grasp_html(result: GraspResult, path: Path, title: str = "", max_scene_points: int = HTML_POINTS, offline: bool = False) -> Path:
    """An interactive view (plotly): the fused scene, the chosen cluster, the keypoints, the task
    frame's axes and the gripper at the pick pose (fingers, palm and approach); see
    :func:`pose_view_html` for ``offline``."""
    fused = np.asarray(result.scene.fused if result.scene.fused is not None else result.scene.points)
    clouds = {"fused scene": (fused, "lightgray"), "chosen cluster": (np.asarray(result.scene.points), "steelblue")}
    return pose_view_html(path, title, clouds, result.keypoints, {"task frame": result.frame}, {"gripper (pick)": result.pick}, max_scene_points, offline)


__all__ = ["GRIPPER_SKETCH", "HTML_POINTS", "GraspDemo", "GraspResult", "Transfer", "grasp_from_frames", "grasp_html", "load_demo", "pose_view_html", "prepare_transfer"]
