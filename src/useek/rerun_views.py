"""Rerun views (``.rrd`` files, ``pip install rerun-sdk``): what a detection, a grasp, a place or a
simulated episode saw and chose, to open in the Rerun viewer (``rerun FILE.rrd``).

Entities, in the world frame (metres):

- ``world/<cloud>``: clouds (the fused scene, the object, the held object, the target);
- ``world/keypoints``: keypoints as points whose class id (and label) is their channel;
- ``world/<frame>``: task frames as three arrows (x red, y green, z blue);
- ``world/<gripper>``: gripper poses as line sketches (fingers, palm, approach);
- for an episode, on the ``sim_time`` timeline: ``world/hand`` (the hand's pose every
  ``every`` simulation steps), ``world/hand_path`` (its path so far, at each stage) and
  ``stage`` (the episode's current stage, as text).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: Points logged per cloud (a seeded subsample beyond it).
RERUN_POINTS = 20000
#: Colours of the frames' x, y and z arrows.
AXIS_COLORS = ((230, 40, 40), (40, 180, 40), (40, 80, 230))


def _rerun():
    try:
        import rerun as rr
    except ImportError:
        raise ValueError("--rerun needs the Rerun SDK: pip install rerun-sdk") from None
    return rr


def recording(path: str | Path, application: str = "useek") -> Any:
    """A Rerun recording stream saving to ``path`` (``.rrd``).

    Raises:
        ValueError: the Rerun SDK is not installed, or ``path`` does not end in ``.rrd``.
    """
    rr = _rerun()
    path = Path(path)
    if path.suffix != ".rrd":
        raise ValueError(f"{path}: a Rerun recording is a .rrd file")
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application)
    rec.save(str(path))
    return rec


def _thin(points: np.ndarray, limit: int) -> np.ndarray:
    P = np.asarray(points, dtype=np.float32)
    if len(P) > limit:
        P = P[np.random.default_rng(0).choice(len(P), limit, replace=False)]
    return P


def log_cloud(rec: Any, name: str, points: np.ndarray, color: tuple[int, int, int], limit: int = RERUN_POINTS) -> None:
    """``points`` (N, 3) as ``world/<name>``."""
    rr = _rerun()
    rec.log(f"world/{name}", rr.Points3D(_thin(points, limit), colors=[color], radii=0.002))


def log_keypoints(rec: Any, keypoints: np.ndarray) -> None:
    """Keypoints (K, 3), each with its channel as class id and label."""
    rr = _rerun()
    from useek.visualization import channel_colors

    K = np.asarray(keypoints, dtype=np.float32)
    colors = (255 * np.asarray(channel_colors(len(K)))[:, :3]).astype(np.uint8)
    rec.log("world/keypoints", rr.Points3D(K, colors=colors, radii=0.01, class_ids=np.arange(len(K)), labels=[str(i) for i in range(len(K))]))


def log_frame(rec: Any, name: str, pose: np.ndarray, length: float = 0.08) -> None:
    """A 4x4 pose as three arrows from its origin."""
    rr = _rerun()
    T = np.asarray(pose, dtype=np.float64)
    rec.log(f"world/{name}", rr.Arrows3D(origins=[T[:3, 3]] * 3, vectors=(length * T[:3, :3].T), colors=AXIS_COLORS))


def log_gripper(rec: Any, name: str, pose: np.ndarray) -> None:
    """A parallel gripper at a 4x4 pose (the sketch of :data:`useek.perception.grasp.GRIPPER_SKETCH`)."""
    rr = _rerun()
    from useek.perception.grasp import GRIPPER_SKETCH

    T = np.asarray(pose, dtype=np.float64)
    G = GRIPPER_SKETCH @ T[:3, :3].T + T[:3, 3]
    breaks = np.flatnonzero(np.isnan(G[:, 0]))
    strips = [s for s in np.split(G, breaks) if len(s)]
    rec.log(f"world/{name}", rr.LineStrips3D([s[~np.isnan(s[:, 0])] for s in strips], colors=[(20, 20, 20)], radii=0.003))


def log_detection(path: str | Path, cloud: np.ndarray, keypoints: np.ndarray) -> Path:
    """A cloud and its keypoints, as ``path``."""
    rec = recording(path)
    log_cloud(rec, "cloud", cloud, (150, 150, 150))
    log_keypoints(rec, keypoints)
    rec.flush()
    return Path(path)


def log_grasp(path: str | Path, result: Any) -> Path:
    """A :class:`~useek.perception.grasp.GraspResult`: the fused scene, the chosen object, keypoints,
    task frame and the gripper at the pick and pre-grasp poses."""
    rec = recording(path)
    if result.scene.fused is not None:
        log_cloud(rec, "fused_scene", result.scene.fused, (190, 190, 190))
    log_cloud(rec, "object", result.scene.points, (70, 130, 180))
    log_keypoints(rec, result.keypoints)
    log_frame(rec, "task_frame", result.frame)
    log_gripper(rec, "gripper_pick", result.pick)
    log_gripper(rec, "gripper_pre_grasp", result.pre_grasp)
    rec.flush()
    return Path(path)


def log_place(path: str | Path, result: Any) -> Path:
    """A :class:`~useek.perception.place.PlaceResult`: the held object, keypoints, its frame now and
    the target's, the target cloud, and the gripper now and at the place."""
    rec = recording(path)
    if result.held.fused is not None:
        log_cloud(rec, "fused_scene", result.held.fused, (190, 190, 190))
    log_cloud(rec, "held_object", result.held.points, (70, 130, 180))
    log_cloud(rec, "target", result.target_points, (240, 150, 40))
    log_keypoints(rec, result.keypoints)
    log_frame(rec, "object_frame_now", result.frame)
    log_frame(rec, "target_frame", result.target_frame)
    log_gripper(rec, "gripper_now", result.hand)
    log_gripper(rec, "gripper_place", result.place)
    rec.flush()
    return Path(path)


class EpisodeLog:
    """A simulated episode as a Rerun recording: call :meth:`attach` with the scene and the
    robot, :meth:`stage` at each stage, :meth:`clouds` with what the method saw; the hand's
    pose is logged every ``every`` simulation steps (1/240 s each) on the ``sim_time`` timeline."""

    def __init__(self, path: str | Path, every: int = 24) -> None:
        self.rec = recording(path)
        self.every = every
        self.path: list[np.ndarray] = []
        self._scene = None
        self._hand = None

    def attach(self, scene: Any, hand_pose) -> None:
        """Log ``hand_pose()`` (a 4x4) as the scene steps."""
        self._scene, self._hand = scene, hand_pose
        scene.step_hooks.append(self._tick)

    def _time(self, steps: int) -> None:
        self.rec.set_time("sim_time", duration=steps / 240.0)

    def _tick(self, steps: int) -> None:
        if steps % self.every:
            return
        self._time(steps)
        T = np.asarray(self._hand(), dtype=np.float64)
        self.path.append(T[:3, 3].astype(np.float32))
        log_gripper(self.rec, "hand", T)

    def _log_path(self) -> None:
        if self.path:
            self.rec.log("world/hand_path", _rerun().LineStrips3D([np.asarray(self.path)], colors=[(200, 60, 160)], radii=0.002))

    def stage(self, name: str) -> None:
        """Log the stage's name, and the hand's path up to it (once per stage, not per tick)."""
        rr = _rerun()
        if self._scene is not None:
            self._time(getattr(self._scene, "steps", 0))
        self._log_path()
        self.rec.log("stage", rr.TextDocument(name))

    def close(self) -> None:
        self.rec.flush()


__all__ = ["AXIS_COLORS", "EpisodeLog", "RERUN_POINTS", "log_cloud", "log_detection", "log_frame", "log_grasp", "log_gripper", "log_keypoints", "log_place", "recording"]
