"""What the episode's cameras give the methods: the object's cloud before the grasp (its pixels of
the segmentation buffer, or the whole images cut by the scene path), the held object's cloud after
it (:func:`useek.perception.in_hand.held_object_cloud`: the same code a real robot runs on its
frames and joint state), and the ``.npz`` of what the methods saw."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from useek.sim.cameras import corner_cameras, fitting_distance, hand_cameras, observe_cloud


def observe(scene, body: int, cfg, rng: np.random.Generator, near: np.ndarray) -> np.ndarray:
    """The method's cloud of ``body`` on the table: its pixels in the segmentation buffer, or with
    ``cfg.perception == "scene"`` the whole images cut by the scene path (the cluster nearest
    ``near``, where the object was put)."""
    if cfg.perception == "scene":
        from useek.sim.recording import observe_scene_cloud

        return observe_scene_cloud(scene.client, near, cfg.camera, rng, cfg.n_points)
    return observe_cloud(scene.client, body, cfg.camera, rng, cfg.n_points)


@lru_cache(maxsize=1)
def simulated_robot():
    """The simulator's Panda as a URDF model (for the self-filter)."""
    from useek.robot.panda import panda_model

    return panda_model()


@dataclass
class HeldView:
    """One look at the held object: its cloud (what the method sees), the hand pose from the
    joint state, and how many object points the self-filter and the selection kept."""

    cloud: np.ndarray
    hand: np.ndarray
    points: int
    frames: list = None  # the rendered CameraFrames the cloud was cut from


def observe_held(
    scene, panda, body: int, cfg, rng: np.random.Generator, expected_centre: np.ndarray, radius: float, robot_in_view: bool = True
) -> HeldView:
    """Look at the object the hand holds with the closed loop's cameras (``task``: the corner
    cameras; ``hand``: four cameras aimed at ``expected_centre``, where the robot expects the
    object, far enough for an object of ``radius`` to be in view). With the segmentation perception the object's pixels are its mask; with the scene
    perception nothing is masked. Both go through the self-filter and the nearest-cluster choice
    of :func:`~useek.perception.in_hand.held_object_cloud`, from the rendered frames and the
    measured joint state only. ``robot_in_view=False`` renders the same views with the robot set
    aside and no self-filter (the occlusion diagnostic).

    Raises:
        SceneError: no object left near the hand.
    """
    from useek.geometry.sampling import resample_cloud
    from useek.perception.in_hand import InHandSettings, held_object_cloud
    from useek.perception.segmentation import SceneSettings
    from useek.robot.panda import GRASP_LINK
    from useek.sim.instances import set_aside
    from useek.sim.recording import WORKSPACE_MAX, WORKSPACE_MIN, render_views

    loop = cfg.execution.closed_loop
    distance = fitting_distance(radius, cfg.camera.fov, loop.camera_distance)
    cameras = corner_cameras() if loop.cameras == "task" else hand_cameras(expected_centre, distance)
    masked = cfg.perception != "scene"
    with set_aside(scene.client, panda.body, active=not robot_in_view):
        frames = [v.frame for v in render_views(scene.client, cameras, cfg.camera, rng, mask_body=body if masked else None)]
    settings = InHandSettings(loop.margin, scene=SceneSettings(WORKSPACE_MIN, WORKSPACE_MAX, support_plane=False))
    cut, hand = held_object_cloud(frames, simulated_robot(), panda.joint_state(), GRASP_LINK, settings, use_masks=masked, filter_robot=robot_in_view)
    cloud = np.asarray(cut.points, dtype=np.float64)
    return HeldView(cloud[resample_cloud(cloud, cfg.n_points)] if len(cloud) > cfg.n_points else cloud, hand, len(cloud), frames)


def record_look(folder: Path, view: HeldView, joint_state, demo_cloud: np.ndarray, demo_gripper: np.ndarray, demo_keypoints, target_cloud: np.ndarray, truth: dict) -> Path:
    """Write one look as a real robot would have it, for ``useek place``: ``held/`` (the frames,
    :mod:`useek.perception.frames`), ``joint_state.json`` (:mod:`useek.robot.state`),
    ``demo/demo.json`` with ``demo/demo.ply`` (:mod:`useek.perception.grasp`), ``target.ply`` (the
    target cloud) and ``truth.json`` (what the episode computed and the ground truth; read by no
    command)."""
    import json

    from useek.data.cloud_io import write_cloud
    from useek.perception.frames import write_frames
    from useek.robot.state import write_joint_state

    folder = Path(folder)
    write_frames(folder / "held", view.frames)
    write_joint_state(folder / "joint_state.json", joint_state)
    (folder / "demo").mkdir(parents=True, exist_ok=True)
    write_cloud(folder / "demo" / "demo.ply", np.asarray(demo_cloud, dtype=np.float32), binary=True)
    demo = {"cloud": "demo.ply", "gripper_pose": np.asarray(demo_gripper).tolist(), "keypoints": {str(k): np.asarray(v).tolist() for k, v in demo_keypoints.items()}}
    (folder / "demo" / "demo.json").write_text(json.dumps(demo, indent=1) + "\n")
    write_cloud(folder / "target.ply", np.asarray(target_cloud, dtype=np.float32), binary=True)
    (folder / "truth.json").write_text(json.dumps(truth, indent=1) + "\n")
    return folder


def save_observations(
    path: Path,
    cfg,
    demos,
    clouds: tuple[np.ndarray, np.ndarray],
    surfaces: tuple[np.ndarray, np.ndarray],
    poses: tuple[np.ndarray, np.ndarray],
    intended: dict[str, np.ndarray],
) -> None:
    """Write what an episode's methods saw to the ``.npz`` ``path``, to replay a method on it
    without physics: the observed ``cloud`` and ``target_cloud`` (world, metres), complete
    ``surface`` and ``target_surface`` clouds of the same objects (``cfg.n_points`` ground-truth
    samples, which no method sees in an episode), the object's true ``initial`` and ``target``
    poses (4x4; their motion ``target @ inv(initial)`` is the exact one only when
    ``target_model`` is the instance), per demo grasp ``demo_cloud/<name>``,
    ``demo_gripper/<name>`` and the instance's ground-truth grasp ``truth_pick/<name>`` (with a
    place demonstration also ``demo_place_cloud/<name>`` and ``demo_place_gripper/<name>``), and
    the names ``instance``, ``target_model``, ``category``."""
    from useek.geometry.sampling import resample_cloud

    arrays: dict[str, np.ndarray] = {
        "cloud": np.asarray(clouds[0], dtype=np.float32),
        "target_cloud": np.asarray(clouds[1], dtype=np.float32),
        **{name: np.asarray(s[resample_cloud(s, cfg.n_points)], dtype=np.float32) for name, s in zip(("surface", "target_surface"), surfaces)},
        "initial": np.asarray(poses[0], dtype=np.float64),
        "target": np.asarray(poses[1], dtype=np.float64),
        "instance": np.asarray(cfg.instance_model),
        "target_model": np.asarray(cfg.target_model),
        "category": np.asarray(cfg.category),
    }
    for demo in demos:
        arrays[f"demo_cloud/{demo.name}"] = np.asarray(demo.cloud, dtype=np.float32)
        arrays[f"demo_gripper/{demo.name}"] = np.asarray(demo.gripper, dtype=np.float64)
        if demo.place is not None:
            arrays[f"demo_place_cloud/{demo.name}"] = np.asarray(demo.place[0], dtype=np.float32)
            arrays[f"demo_place_gripper/{demo.name}"] = np.asarray(demo.place[1], dtype=np.float64)
        if demo.name in intended:
            arrays[f"truth_pick/{demo.name}"] = np.asarray(intended[demo.name], dtype=np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


__all__ = ["HeldView", "observe", "observe_held", "record_look", "save_observations", "simulated_robot"]
