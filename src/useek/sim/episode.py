"""One pick-and-place episode: observe, transfer the demo grasp, plan, grasp, lift, place, score.

Flow (all in a fresh headless scene):

1. the demo object stands upright; the cameras observe it; each scripted demo grasp of the task
   gives one method instance (cached per process: the demo is the same for every episode);
2. the test instance is put in a random SE(3) pose on a support and observed; the target
   instance is put at the target pose, observed and removed;
3. for each demo and both symmetric finger orders (the parallel gripper is symmetric under a
   half turn about its approach axis), the pick pose and its pre-grasp pose are solved by IK and
   the first reachable one is planned to (RRT-Connect);
4. approach, close, release the support, lift: grasp success = lifted by ``success_lift`` with a
   finger still on the object;
5. move to the place pose (planned with the object in hand) and score the object's frame, from
   ground-truth keypoints, against the target's.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from useek.geometry.transforms import make_transform, rotation_angle
from useek.manipulation.frames import frame_rule, task_frame
from useek.manipulation.imitation import approach_pose
from useek.sim.cameras import CameraSettings, observe_cloud
from useek.sim.methods import FrameMethod, build_frame_method
from useek.sim.tasks import TaskSpec, demo_gripper_pose, rotation_errors, task_spec

HALF_TURN_Z = make_transform(np.diag([-1.0, -1.0, 1.0]))
DEMO_POSITION = (0.5, 0.25, 0.0)
EVAL_ORIGIN_FRACTION = 0.5


@dataclass
class EpisodeConfig:
    """Everything one episode needs (picklable, for worker processes)."""

    category: str
    method: str
    data_root: str
    demo_model: str
    instance_model: str
    target_model: str
    episode: int
    seed: int = 0
    model: str | None = None
    camera: CameraSettings = field(default_factory=CameraSettings)
    n_points: int = 2048
    record: str | None = None  # a picture strip of the episode (.png) or an animation (.gif)
    ndf_settings: tuple[int, int, int] | None = None  # NDF (starts, queries, iterations)
    scanned_root: str | None = None  # instance and target are scanned objects under it (mug task)
    scanned_scale: float = 1.0


@dataclass
class EpisodeResult:
    """One line of ``episodes.jsonl``."""

    episode: int
    instance: str
    grasp_success: bool = False
    overall_success: bool = False
    pos_err_m: float | None = None
    rot_err_rad: float | None = None
    inference_s: float = 0.0
    failure: str | None = None
    demo: str | None = None
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_DEMO_CACHE: dict[tuple, list[tuple[str, FrameMethod, np.ndarray]]] = {}


def _observe(scene, body: int, cfg: EpisodeConfig, rng: np.random.Generator) -> np.ndarray:
    return observe_cloud(scene.client, body, cfg.camera, rng, cfg.n_points)


def _demos(scene, task: TaskSpec, cfg: EpisodeConfig) -> list[tuple[str, FrameMethod, np.ndarray]]:
    """``(demo name, method, demo gripper pose)`` per scripted demo grasp (cached)."""
    from useek.sim.scene import lowest_point_lift

    key = (cfg.category, cfg.method, cfg.data_root, cfg.demo_model, cfg.model, cfg.camera, cfg.n_points, cfg.ndf_settings)
    if key in _DEMO_CACHE:
        return _DEMO_CACHE[key]
    z = lowest_point_lift(Path(cfg.data_root), cfg.category, cfg.demo_model, task.demo_rotation, clearance=0.0)
    pose = make_transform(task.demo_rotation, np.asarray(DEMO_POSITION) + [0, 0, z])
    demo = scene.add_procedural_object(Path(cfg.data_root), cfg.category, cfg.demo_model, pose)
    cloud = _observe(scene, demo.body, cfg, np.random.default_rng([cfg.seed, 10**6]))
    truth = demo.world_keypoints(scene.client)
    scene.client.removeBody(demo.body)
    rule = frame_rule(cfg.category)
    out = []
    for grasp in task.grasps:
        gripper = demo_gripper_pose(grasp, truth, task.demo_rotation)
        out.append((grasp.name, build_frame_method(cfg.method, rule, cloud, gripper, truth, cfg.model, cfg.ndf_settings), gripper))
    _DEMO_CACHE[key] = out
    return out


def _gt_frame(keypoints: dict[int, np.ndarray], surface: np.ndarray, category: str) -> np.ndarray:
    """The task frame from ground truth: annotated keypoints and mesh surface samples."""
    return task_frame(frame_rule(category), keypoints, surface, EVAL_ORIGIN_FRACTION)


def run_episode(cfg: EpisodeConfig) -> EpisodeResult:
    """Run one episode; failures (IK, planning, a dropped object) are recorded, not raised."""
    from useek.sim.scene import Scene

    start = time.perf_counter()
    task = task_spec(cfg.category)
    rng = np.random.default_rng([cfg.seed, cfg.episode])
    result = EpisodeResult(cfg.episode, cfg.instance_model)
    recorder = _Recorder(cfg.record)
    with Scene(cfg.seed) as scene:
        recorder.attach(scene)
        try:
            return _run(cfg, task, rng, result, scene, recorder)
        finally:
            result.wall_s = time.perf_counter() - start
            outcome = "placed on target" if result.overall_success else (result.failure or "")
            recorder.save(f"{cfg.method}, {cfg.instance_model}: {outcome}")


class _Recorder:
    """Pictures of an episode (only when ``path`` is set): its key moments as one strip
    (``.png``), or an animation (``.gif``) with a frame every ``every`` simulation steps and one
    at each key moment, captioned with the latest moment."""

    def __init__(self, path: str | None, every: int = 24) -> None:
        self.path = path
        self.gif = bool(path) and str(path).lower().endswith(".gif")
        self.every = every
        self.caption = "observing"
        self.frames: list[tuple[np.ndarray, str]] = []
        self._scene = None

    def attach(self, scene) -> None:
        self._scene = scene
        if self.gif:
            scene.step_hooks.append(self._tick)

    def _frame(self) -> np.ndarray:
        from useek.sim.cameras import render_rgb

        return render_rgb(self._scene.client)

    def _tick(self, steps: int) -> None:
        if steps % self.every == 0:
            self.frames.append((self._frame(), self.caption))

    def phase(self, title: str) -> None:
        """Caption the animation frames that follow."""
        self.caption = title

    def snap(self, scene, title: str) -> None:
        if self.path:
            self.caption = title
            self.frames.append((self._frame(), title))

    def save(self, title: str) -> None:
        if self.path and self.frames:
            from useek.visualization import save_gif, save_image_strip

            images, titles = zip(*self.frames)
            if self.gif:
                save_gif(list(images) + [images[-1]] * 10, list(titles) + [title] * 10, Path(self.path))
            else:
                save_image_strip(list(images), list(titles), Path(self.path), title)


@dataclass
class _Grasp:
    """The grasp an episode executes: which demo, the poses and the planned approach."""

    demo: str
    pick: np.ndarray
    frame: np.ndarray
    target_frame: np.ndarray
    q_pre: np.ndarray
    q_pick: np.ndarray
    path: list


def _choose_grasp(panda, scene, demos, obj, cloud: np.ndarray, target_cloud: np.ndarray, target_truth, result: EpisodeResult) -> _Grasp | None:
    """Transfer every demo (and its half-turn twin); the first one that IK reaches and the planner
    connects. None, with ``result.failure`` set, when there is none."""
    from useek.sim.panda import IKError
    from useek.sim.planner import PlanningError

    reasons = []
    for name, method, demo_gripper in demos:
        try:
            frame, seconds = method.frame(cloud, obj.world_keypoints(scene.client))
            target_frame, seconds2 = method.frame(target_cloud, target_truth)
        except ValueError as exc:
            reasons.append(f"{name}: no frame ({exc})")
            continue
        grasp_pose, seconds3 = method.pick(cloud, frame, demo_gripper)
        result.inference_s = max(result.inference_s, seconds + seconds2 + seconds3)
        for flip in (np.eye(4), HALF_TURN_Z):
            pick = grasp_pose @ flip
            try:
                q_pre = panda.inverse(approach_pose(pick, 0.10))
                q_pick = panda.inverse(pick, seed_q=q_pre)
            except IKError:
                reasons.append(f"{name}: ik")
                continue
            try:
                path = panda.plan(q_pre, [scene.table, obj.body])
            except PlanningError:
                reasons.append(f"{name}: planning")
                continue
            return _Grasp(name, pick, frame, target_frame, q_pre, q_pick, path)
    kind = "ik" if reasons and all(r.endswith("ik") for r in reasons) else ("planning" if any(r.endswith("planning") for r in reasons) else "no frame")
    result.failure = f"{kind} ({'; '.join(reasons[:4])})"
    return None


def _grasp_and_lift(panda, scene, obj, grasp: _Grasp, task: TaskSpec, recorder: _Recorder, result: EpisodeResult) -> np.ndarray | None:
    """Approach, close, release the support, lift; the lifted joints, or None (failure set)."""
    from useek.sim.panda import IKError
    from useek.sim.planner import densify

    recorder.phase(f"approaching the {grasp.demo} grasp")
    panda.follow(grasp.path, 0.04)
    panda.follow(densify([grasp.q_pre, grasp.q_pick], 0.02), 0.04, settle_steps=30)
    recorder.phase("closing the fingers, lifting")
    panda.set_fingers(0.0, steps=100)
    scene.release(obj)
    z0 = obj.pose(scene.client)[2, 3]
    lifted_pose = make_transform(grasp.pick[:3, :3], grasp.pick[:3, 3] + [0, 0, task.lift])
    try:
        q_lift = panda.inverse(lifted_pose, seed_q=grasp.q_pick)
    except IKError:
        result.failure = "ik (lift)"
        return None
    panda.follow(densify([panda.joints(), q_lift], 0.02), 0.0, settle_steps=60)
    lifted = obj.pose(scene.client)[2, 3] - z0
    recorder.snap(scene, f"grasped and lifted {lifted:.2f} m")
    result.grasp_success = bool(lifted >= task.success_lift and panda.finger_contacts(obj.body) >= 1)
    if not result.grasp_success:
        result.failure = f"grasp (lifted {lifted:.3f} m)"
        return None
    return q_lift


def _place_and_score(
    panda, scene, obj, grasp: _Grasp, q_lift: np.ndarray, target, task: TaskSpec, category: str, recorder: _Recorder, result: EpisodeResult
) -> None:
    """Carry the object to the place pose and score its ground-truth frame against the target's."""
    from useek.sim.panda import IKError
    from useek.sim.planner import PlanningError, densify

    place = grasp.target_frame @ np.linalg.inv(grasp.frame) @ grasp.pick
    pre_place = make_transform(place[:3, :3], place[:3, 3] + [0, 0, 0.10])
    try:
        q_preplace = panda.inverse(pre_place, seed_q=q_lift)
        q_place = panda.inverse(place, seed_q=q_preplace)
        path = panda.plan(q_preplace, [scene.table], held=obj.body)
    except IKError:
        result.failure = "ik (place)"
        return
    except PlanningError:
        result.failure = "planning (place)"
        return
    recorder.phase("carrying to the place pose")
    panda.follow(path, 0.0)
    panda.follow(densify([q_preplace, q_place], 0.02), 0.0, settle_steps=60)
    recorder.snap(scene, "at the place pose")
    if panda.finger_contacts(obj.body) == 0:
        result.failure = "dropped on the way"
        return
    achieved = _gt_frame(obj.world_keypoints(scene.client), obj.world_surface(scene.client), category)
    wanted = _gt_frame(*target, category)
    result.pos_err_m = float(np.linalg.norm(achieved[:3, 3] - wanted[:3, 3]))
    errs = rotation_errors(achieved, wanted)
    result.rot_err_rad = float(rotation_angle(wanted[:3, :3].T @ achieved[:3, :3]))
    result.overall_success = bool(result.pos_err_m <= task.position_tolerance and (errs <= task.angle_tolerance).all())
    if not result.overall_success:
        result.failure = f"placed off target ({result.pos_err_m:.3f} m, {np.round(errs, 3).tolist()} rad)"


def _add_instance(scene, cfg: EpisodeConfig, model_id: str, rotation: np.ndarray, position_for_lift):
    """Put a test instance (procedural, or scanned when ``cfg.scanned_root`` is set) with
    ``rotation`` at ``position_for_lift(lift)``, where ``lift`` puts its lowest point on the table."""
    from useek.sim.scene import lift_for, lowest_point_lift

    if cfg.scanned_root is not None:
        scanned = _scanned(cfg.scanned_root, model_id, cfg.scanned_scale)
        position = position_for_lift(lift_for(scanned.vertices, rotation, clearance=0.0))
        return scene.add_scanned_object(scanned, make_transform(rotation, position))
    position = position_for_lift(lowest_point_lift(Path(cfg.data_root), cfg.category, model_id, rotation, clearance=0.0))
    return scene.add_procedural_object(Path(cfg.data_root), cfg.category, model_id, make_transform(rotation, position))


@lru_cache(maxsize=16)
def _scanned(root: str, name: str, scale: float):
    """A scanned object, loaded once per process (every episode of a run reuses it)."""
    from useek.sim.scanned import load_scanned

    return load_scanned(root, name, scale)


def _run(cfg: EpisodeConfig, task: TaskSpec, rng: np.random.Generator, result: EpisodeResult, scene, recorder: _Recorder) -> EpisodeResult:
    from useek.sim.panda import Panda

    panda = Panda(scene)
    demos = _demos(scene, task, cfg)

    R = task.initial_rotation(rng)
    obj = _add_instance(scene, cfg, cfg.instance_model, R, lambda lift: task.initial_position(rng, lift))
    cloud = _observe(scene, obj.body, cfg, rng)
    recorder.snap(scene, "initial pose (held by a support)")

    target_pose = task.target_pose(rng)
    target = _add_instance(scene, cfg, cfg.target_model, target_pose[:3, :3], lambda lift: target_pose[:3, 3])
    target_cloud = _observe(scene, target.body, cfg, rng)
    target_truth = target.world_keypoints(scene.client)
    target_surface = target.world_surface(scene.client)
    scene.client.removeBody(target.body)

    grasp = _choose_grasp(panda, scene, demos, obj, cloud, target_cloud, target_truth, result)
    if grasp is None:
        return result
    result.demo = grasp.demo
    q_lift = _grasp_and_lift(panda, scene, obj, grasp, task, recorder, result)
    if q_lift is not None:
        _place_and_score(panda, scene, obj, grasp, q_lift, (target_truth, target_surface), task, cfg.category, recorder, result)
    return result


__all__ = ["EpisodeConfig", "EpisodeResult", "run_episode"]
