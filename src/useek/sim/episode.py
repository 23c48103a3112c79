"""One pick-and-place episode: observe, transfer the demo grasp, plan, grasp, lift, place, score.

Flow (all in a fresh headless scene):

1. the demo object stands upright; the cameras observe it; each scripted demo grasp of the task
   gives one method instance (cached per process: the demo is the same for every episode). For a
   method that learns the place from a demonstration (``ndf-place-demo``) the demo object is
   also put at the task's demo place pose and observed there, and the demo gripper carried with it;
2. initial and target poses are drawn (seeded) until the ground-truth grasp is executable there
   (:mod:`useek.sim.feasibility`; ``all_poses`` keeps the first draw);
3. the test instance is put in its initial pose on a support and observed; the target instance
   is put at the target pose, observed and removed (observed: the object's pixels of the
   segmentation buffer, or with ``perception="scene"`` the whole images cut by
   :mod:`useek.perception`, the cluster nearest where the object was put, the target recorded
   with the object out of view);
4. each demo's transferred grasp, its half-turn twin (the parallel gripper is symmetric under a
   half turn about its approach axis), then small seeded perturbations of them are tried: the
   first whose pre-grasp has a collision-free IK solution, whose straight approach is
   continuous, and to whose pre-grasp OMPL plans a path, is executed; how far each transferred
   grasp lies from the instance's own ground-truth grasp of that demo is recorded (a diagnostic,
   read by no method), and at step 6 how far the commanded place lies from the exact one;
5. approach, move straight in, close, release the support, lift straight up: grasp success =
   lifted by ``success_lift`` with a finger still on the object;
6. move to the pre-place pose (planned with the object in hand), lower it straight to the place
   pose and score the object's frame, from ground-truth keypoints, against the target's. The
   object's slip in the hand is measured after the lift and at the place pose.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from useek.checks import check_fields
from useek.geometry.transforms import make_transform, pose_error, rotation_angle
from useek.manipulation.frames import frame_rule, task_frame
from useek.manipulation.imitation import GraspTransfer, approach_pose
from useek.sim.cameras import CameraSettings, observe_cloud
from useek.sim.episode_recorder import EpisodeRecorder
from useek.sim.feasibility import HALF_TURN_Z, InfeasibleEpisode, grasp_offset, ground_truth_picks, sample_feasible_poses
from useek.sim.methods import FrameMethod, build_frame_method, needs_place_demo, target_frame_of
from useek.sim.settings import ExecutionSettings
from useek.sim.tasks import TaskSpec, demo_gripper_pose, rotation_errors, task_spec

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
    observations: str | None = None  # an .npz of what the methods saw (see save_observations)
    ndf_settings: tuple[float, ...] | None = None  # NDF (starts, queries, iterations[, box half-extents])
    scanned_root: str | None = None  # instance and target are declared objects under it
    scanned_scale: float = 1.0
    objects_file: str | None = None  # their declarations (None: the shipped scanned mug and cups)
    tasks_file: str | None = None  # a user task file registered before the episode (useek.sim.tasks)
    rules_file: str | None = None  # a user frame-rule file registered before the episode
    demo_declared: bool = False  # the demo is a declared object too (a category with no procedural shapes)
    execution: ExecutionSettings = field(default_factory=ExecutionSettings)
    all_poses: bool = False  # keep the first pose draw, feasible for the ground truth or not
    max_pose_draws: int = 15  # per instance
    spare_models: tuple[str, ...] = ()  # instances tried in turn when instance_model has no feasible pose
    perception: str = "segmentation"  # "segmentation" (PyBullet's buffer) or "scene" (useek.perception, no mask)

    def __post_init__(self) -> None:
        check_fields(self)
        from useek.sim.recording import PERCEPTIONS

        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")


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
    candidate: str | None = None  # which grasp candidate was executed ("nominal", "half turn", "perturbed k")
    pose_draws: int = 0  # pose draws until a feasible one (1 with all_poses), over every instance tried
    skipped_instances: int = 0  # instances with no feasible pose, replaced by a spare
    planning_s: float = 0.0  # OMPL planning time (approach and carry)
    slip_lift_m: float | None = None  # object motion in the hand from closing to the end of the lift
    slip_lift_rad: float | None = None
    slip_carry_m: float | None = None  # ... from closing to the place pose
    slip_carry_rad: float | None = None
    # the transferred (nominal) grasp against the instance's ground-truth grasp of the same demo,
    # the smaller over its half-turn twin; of the demo whose angle is smallest (None: no frame)
    pick_offset_m: float | None = None
    pick_offset_rad: float | None = None
    # the commanded place pose against the place that moves the object exactly from its initial
    # to its target pose with the executed pick: the method's place error before any slip (None:
    # no place computed, or a target instance other than the picked one)
    place_offset_m: float | None = None
    place_offset_rad: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class DemoGrasp:
    """One scripted demo grasp, the demo cloud and gripper pose it was built from (world frame)
    and the method built from them."""

    name: str
    method: FrameMethod
    cloud: np.ndarray
    gripper: np.ndarray
    place: tuple[np.ndarray, np.ndarray] | None = None  # (cloud, gripper) of the place demonstration


_DEMO_CACHE: dict[tuple, list[DemoGrasp]] = {}


def _observe(scene, body: int, cfg: EpisodeConfig, rng: np.random.Generator, near: np.ndarray) -> np.ndarray:
    """The method's cloud of ``body``: its pixels in the segmentation buffer, or with
    ``perception="scene"`` the whole images cut by the scene path (the cluster nearest ``near``,
    where the object was put)."""
    if cfg.perception == "scene":
        from useek.sim.recording import observe_scene_cloud

        return observe_scene_cloud(scene.client, near, cfg.camera, rng, cfg.n_points)
    return observe_cloud(scene.client, body, cfg.camera, rng, cfg.n_points)


def demo_cache_key(cfg: EpisodeConfig) -> tuple:
    """What the demo of an episode depends on (:func:`_demos` caches it per process under this
    key): everything but the episode's own instance, target, poses and outputs. The task and
    frame-rule files and the declared objects are in it, so that episodes run in one process with
    another task file or object set never reuse a demo made for the first."""
    return (
        cfg.category, cfg.method, cfg.data_root, cfg.demo_model, cfg.demo_declared, cfg.model, cfg.camera, cfg.n_points, cfg.ndf_settings, cfg.seed,
        cfg.perception, cfg.tasks_file, cfg.rules_file, cfg.scanned_root, cfg.scanned_scale, cfg.objects_file, cfg.execution,
    )


def _demos(scene, task: TaskSpec, cfg: EpisodeConfig) -> list[DemoGrasp]:
    """One :class:`DemoGrasp` per scripted demo grasp of the task (cached per process, see
    :func:`demo_cache_key`)."""
    key = demo_cache_key(cfg)
    if key in _DEMO_CACHE:
        return _DEMO_CACHE[key]
    cloud, truth = _observe_demo(scene, cfg, task.demo_rotation, lambda lift: np.asarray(DEMO_POSITION) + [0, 0, lift], 0)
    placed, place_pose = None, task.demo_place_pose()
    if needs_place_demo(cfg.method):
        placed = _observe_demo(scene, cfg, place_pose[:3, :3], lambda lift: place_pose[:3, 3], 1)
    rule = frame_rule(cfg.category)
    out = []
    for grasp in task.grasps:
        gripper = demo_gripper_pose(grasp, truth, task.demo_rotation)
        place = None if placed is None else (placed[0], demo_gripper_pose(grasp, placed[1], place_pose[:3, :3]))
        method = build_frame_method(cfg.method, rule, cloud, gripper, truth, cfg.model, cfg.ndf_settings, place)
        out.append(DemoGrasp(grasp.name, method, cloud, gripper, place))
    _DEMO_CACHE[key] = out
    return out


def _observe_demo(scene, cfg: EpisodeConfig, rotation: np.ndarray, position_for_lift, view: int) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Put the demo object with ``rotation`` at ``position_for_lift(lift)``, observe it (the
    sensing stream of demo view ``view``), remove it: its camera cloud and ground-truth keypoints."""
    demo = _add_instance(scene, cfg, cfg.demo_model, rotation, position_for_lift, cfg.demo_declared)
    position = np.asarray(scene.client.getBasePositionAndOrientation(demo.body)[0])
    cloud = _observe(scene, demo.body, cfg, np.random.default_rng([cfg.seed, 10**6 + view]), position)
    truth = demo.world_keypoints(scene.client)
    scene.release(demo)
    scene.client.removeBody(demo.body)
    return cloud, truth


def save_observations(
    path: Path,
    cfg: EpisodeConfig,
    demos: list[DemoGrasp],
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


def _gt_frame(keypoints: dict[int, np.ndarray], surface: np.ndarray, category: str) -> np.ndarray:
    """The task frame from ground truth: annotated keypoints and mesh surface samples."""
    return task_frame(frame_rule(category), keypoints, surface, EVAL_ORIGIN_FRACTION)


def register_user_files(tasks_file: str | None, rules_file: str | None) -> None:
    """Register a user's task and frame-rule files (in this process: episode workers call it too)."""
    from useek.manipulation.frames import register_frame_rules
    from useek.sim.tasks import register_tasks

    if tasks_file is not None:
        register_tasks(tasks_file)
    if rules_file is not None:
        register_frame_rules(rules_file)


def run_episode(cfg: EpisodeConfig) -> EpisodeResult:
    """Run one episode; failures (IK, planning, a dropped object) are recorded, not raised."""
    from useek.sim.scene import Scene

    start = time.perf_counter()
    register_user_files(cfg.tasks_file, cfg.rules_file)
    task = task_spec(cfg.category)
    rng = np.random.default_rng([cfg.seed, cfg.episode])  # poses; sensing and candidates have their own streams
    result = EpisodeResult(cfg.episode, cfg.instance_model)
    recorder = EpisodeRecorder(cfg.record)
    with Scene(cfg.seed, cfg.execution.contact) as scene:
        recorder.attach(scene)
        try:
            return _run(cfg, task, rng, result, scene, recorder)
        finally:
            result.wall_s = time.perf_counter() - start
            outcome = "placed on target" if result.overall_success else (result.failure or "")
            recorder.save(f"{cfg.method}, {cfg.instance_model}: {outcome}")


@dataclass
class _Grasp:
    """The grasp an episode executes: which candidate, the poses and the planned approach."""

    demo: str
    candidate: str
    pick: np.ndarray
    frame: np.ndarray
    target_frame: np.ndarray
    q_pre: np.ndarray
    approach: list  # joint path: current -> pre-grasp (planned)
    descent: list  # joint path: pre-grasp -> grasp (straight line)


def grasp_candidates(pick: np.ndarray, settings: ExecutionSettings, rng: np.random.Generator) -> list[tuple[str, np.ndarray]]:
    """The transferred grasp, its half-turn twin, then ``settings.grasp_perturbations`` seeded
    variations of them: shifted along the closing (y) and approach (z) axes by up to
    ``perturbation_shift`` and turned about the approach axis by up to ``perturbation_angle``."""
    from useek.geometry.transforms import axis_angle_to_matrix

    out = [("nominal", pick), ("half turn", pick @ HALF_TURN_Z)]
    for k in range(settings.grasp_perturbations):
        dy, dz = rng.uniform(-settings.perturbation_shift, settings.perturbation_shift, size=2)
        angle = rng.uniform(-settings.perturbation_angle, settings.perturbation_angle)
        base = out[k % 2][1]
        out.append((f"perturbed {k + 1}", base @ make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), angle), [0.0, dy, dz])))
    return out


def _choose_grasp(panda, scene, demos, obj, cloud: np.ndarray, target_cloud: np.ndarray, target_truth, intended: dict[str, np.ndarray], result: EpisodeResult, rng) -> _Grasp | None:
    """Transfer every demo; try each one's nominal grasp and half-turn twin, then their
    perturbations; the first candidate that IK reaches (pre-grasp free of the table and the
    object), with a straight, continuous approach and a planned path to the pre-grasp, is used.
    None, with ``result.failure`` set, when there is none. ``intended``: the instance's
    ground-truth grasp per demo name, against which ``result.pick_offset_*`` is measured."""
    from useek.sim.panda import IKError
    from useek.sim.planner import PlanningError

    s = panda.settings
    reasons: list[str] = []
    staged: list[list[tuple[str, str, np.ndarray, np.ndarray, np.ndarray]]] = [[], []]
    for demo in demos:
        try:
            frame, seconds = demo.method.frame(cloud, obj.world_keypoints(scene.client))
            target_frame, seconds2 = target_frame_of(demo.method, target_cloud, target_truth)
            grasp_pose, seconds3 = demo.method.pick(cloud, frame)
        except ValueError as exc:
            reasons.append(f"{demo.name}: no frame ({exc})")
            continue
        result.inference_s = max(result.inference_s, seconds + seconds2 + seconds3)
        offset = grasp_offset(grasp_pose, intended[demo.name])
        if result.pick_offset_rad is None or offset[1] < result.pick_offset_rad:
            result.pick_offset_m, result.pick_offset_rad = offset
        for i, (label, pick) in enumerate(grasp_candidates(grasp_pose, s, rng)):
            staged[0 if i < 2 else 1].append((demo.name, label, pick, frame, target_frame))
    free_of_both = panda.collision_checker([scene.table, obj.body])
    free_approach = panda.collision_checker([scene.table], touching=[obj.body])
    for name, label, pick, frame, target_frame in staged[0] + staged[1]:
        try:
            q_pre = panda.inverse(approach_pose(pick, s.approach_distance), is_free=free_of_both, near=panda.joints())
            descent = panda.cartesian_path(q_pre, pick, is_free=free_approach)
        except IKError:
            reasons.append(f"{name} {label}: ik")
            continue
        try:
            plan = panda.plan(q_pre, [scene.table, obj.body])
        except PlanningError:
            reasons.append(f"{name} {label}: planning")
            continue
        result.planning_s += plan.seconds
        return _Grasp(name, label, pick, frame, target_frame, q_pre, plan.path, descent)
    kind = "ik" if reasons and all(r.endswith("ik") for r in reasons) else ("planning" if any(r.endswith("planning") for r in reasons) else "no frame")
    result.failure = f"{kind} ({'; '.join(reasons[:4])})"
    return None


def _slip(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """How far (m, rad) a held object moved in the hand between two ``hand_T_object`` poses."""
    return pose_error(after, before)


def _grasp_and_lift(panda, scene, obj, grasp: _Grasp, task: TaskSpec, recorder: EpisodeRecorder, result: EpisodeResult) -> tuple[np.ndarray, np.ndarray] | None:
    """Approach (planned, then straight in), close, release the support, lift straight up; the
    lifted joints and the object's pose in the hand after closing, or None (failure set)."""
    from useek.sim.panda import IKError

    recorder.phase(f"approaching the {grasp.demo} grasp")
    panda.follow(grasp.approach, 0.04)
    panda.follow(grasp.descent, 0.04, settle_steps=30)
    recorder.phase("closing the fingers, lifting")
    panda.set_fingers(0.0)
    in_hand = panda.hand_T_body(obj.body)
    scene.release(obj)
    z0 = obj.pose(scene.client)[2, 3]
    lifted_pose = make_transform(grasp.pick[:3, :3], grasp.pick[:3, 3] + [0, 0, task.lift])
    try:
        lift = panda.cartesian_path(panda.joints(), lifted_pose, is_free=panda.collision_checker([scene.table]))
    except IKError:
        result.failure = "ik (lift)"
        return None
    panda.follow(lift, 0.0, holding=True)
    lifted = obj.pose(scene.client)[2, 3] - z0
    result.slip_lift_m, result.slip_lift_rad = _slip(in_hand, panda.hand_T_body(obj.body))
    recorder.snap(scene, f"grasped and lifted {lifted:.2f} m")
    result.grasp_success = bool(lifted >= task.success_lift and panda.finger_contacts(obj.body) >= 1)
    if not result.grasp_success:
        result.failure = f"grasp (lifted {lifted:.3f} m)"
        return None
    return lift[-1], in_hand


def _place_and_score(
    panda, scene, obj, grasp: _Grasp, lifted: tuple[np.ndarray, np.ndarray], target, task: TaskSpec, category: str, recorder: EpisodeRecorder, result: EpisodeResult,
    exact_motion: np.ndarray | None = None,
) -> None:
    """Carry the object to the pre-place pose (planned with the object in the hand), lower it in
    a straight line to the place pose, and score its ground-truth frame against the target's.
    ``exact_motion``: the object's true initial-to-target motion (4x4), against which
    ``result.place_offset_*`` is measured (None: not measured)."""
    from useek.sim.panda import IKError
    from useek.sim.planner import PlanningError

    q_lift, in_hand = lifted
    s = panda.settings
    place = GraspTransfer.place(grasp.target_frame, grasp.frame, grasp.pick)
    if exact_motion is not None:
        result.place_offset_m, result.place_offset_rad = pose_error(place, exact_motion @ grasp.pick)
    pre_place = make_transform(place[:3, :3], place[:3, 3] + [0, 0, s.place_clearance])
    free_held = panda.collision_checker([scene.table], held=obj.body)
    try:
        q_preplace = panda.inverse(pre_place, seed_q=q_lift, is_free=free_held)
        plan = panda.plan(q_preplace, [scene.table], held=obj.body)
        result.planning_s += plan.seconds
        descent = panda.cartesian_path(q_preplace, place)
    except IKError:
        result.failure = "ik (place)"
        return
    except PlanningError:
        result.failure = "planning (place)"
        return
    recorder.phase("carrying to the place pose")
    panda.follow(plan.path, 0.0, holding=True)
    panda.follow(descent, 0.0, holding=True)
    recorder.snap(scene, "at the place pose")
    result.slip_carry_m, result.slip_carry_rad = _slip(in_hand, panda.hand_T_body(obj.body))
    score_at_place_pose(panda.finger_contacts(obj.body), obj.world_keypoints(scene.client), obj.world_surface(scene.client), target, task, category, result)


def score_at_place_pose(finger_contacts: int, keypoints, surface: np.ndarray, target, task: TaskSpec, category: str, result: EpisodeResult) -> None:
    """The episode's outcome once the hand is at the place pose: "dropped on the way" when no
    finger touches the object any more (wherever it lies, it is not scored), else
    :func:`score_placement` of its ground-truth ``keypoints`` and ``surface`` against ``target``."""
    if finger_contacts == 0:
        result.overall_success = False
        result.failure = "dropped on the way"
        return
    score_placement(keypoints, surface, target, task, category, result)


def score_placement(keypoints, surface: np.ndarray, target, task: TaskSpec, category: str, result: EpisodeResult) -> None:
    """Overall success: the object's ground-truth frame (from its keypoints and surface) within
    the task's tolerances of the target's (``target`` = its keypoints and surface)."""
    achieved = _gt_frame(keypoints, surface, category)
    wanted = _gt_frame(*target, category)
    result.pos_err_m = float(np.linalg.norm(achieved[:3, 3] - wanted[:3, 3]))
    errs = rotation_errors(achieved, wanted)
    result.rot_err_rad = float(rotation_angle(wanted[:3, :3].T @ achieved[:3, :3]))
    result.overall_success = bool(result.pos_err_m <= task.position_tolerance and (errs <= task.angle_tolerance).all())
    result.failure = None if result.overall_success else f"placed off target ({result.pos_err_m:.3f} m, {np.round(errs, 3).tolist()} rad)"


def _add_instance(scene, cfg: EpisodeConfig, model_id: str, rotation: np.ndarray, position_for_lift, declared: bool | None = None):
    """Put an object (procedural, or declared when ``declared``, by default when
    ``cfg.scanned_root`` is set) with ``rotation`` at ``position_for_lift(lift)``, where ``lift``
    puts its lowest point on the table."""
    from useek.sim.scene import lift_for

    declared = cfg.scanned_root is not None if declared is None else declared
    position = position_for_lift(lift_for(_vertices_of(cfg, model_id, declared), rotation, clearance=0.0))
    if declared:
        return scene.add_scanned_object(_scanned(cfg.scanned_root, model_id, cfg.scanned_scale, cfg.objects_file), make_transform(rotation, position))
    return scene.add_procedural_object(Path(cfg.data_root), cfg.category, model_id, make_transform(rotation, position))


@lru_cache(maxsize=16)
def _scanned(root: str, name: str, scale: float, objects_file: str | None = None):
    """A declared object, loaded once per process (every episode of a run reuses it)."""
    from useek.sim.scanned import load_scanned

    return load_scanned(root, name, scale, objects_file)


def _poses(scene, panda, task: TaskSpec, cfg: EpisodeConfig, rng: np.random.Generator):
    """The episode's initial and target poses (see :mod:`useek.sim.feasibility`)."""
    from useek.sim.scene import lift_for

    lowest = _vertices_of(cfg, cfg.instance_model)

    def draw_initial(r: np.random.Generator) -> np.ndarray:
        R = task.initial_rotation(r)
        return make_transform(R, task.initial_position(r, lift_for(lowest, R, clearance=0.0)))

    def add(pose: np.ndarray):
        return _add_instance(scene, cfg, cfg.instance_model, pose[:3, :3], lambda lift: pose[:3, 3])

    def clearance(pose: np.ndarray) -> float:  # the lowest point's height at a target pose
        return float(pose[2, 3] - lift_for(lowest, pose[:3, :3], clearance=0.0))

    s = panda.settings
    return sample_feasible_poses(
        scene, panda, task.grasps, draw_initial, task.target_pose, add, rng, s.approach_distance, s.place_clearance,
        cfg.max_pose_draws, check=not cfg.all_poses, target_clearance=clearance,
    )


def _vertices_of(cfg: EpisodeConfig, model_id: str, declared: bool | None = None) -> np.ndarray:
    """The mesh vertices of an object in its body frame (for the lift onto the table)."""
    from useek.sim.scene import procedural_vertices

    if cfg.scanned_root is not None if declared is None else declared:
        return np.asarray(_scanned(cfg.scanned_root, model_id, cfg.scanned_scale, cfg.objects_file).vertices)
    return procedural_vertices(Path(cfg.data_root), cfg.category, model_id)


@contextmanager
def _set_aside(scene, obj, active: bool):
    """With ``active``, move ``obj`` out of the cameras' view and back: the scene path records
    the target cloud alone, as a target given beforehand would be (the segmentation buffer
    needs no such care). No simulation step runs in between."""
    if not active:
        yield
        return
    position, orientation = scene.client.getBasePositionAndOrientation(obj.body)
    scene.client.resetBasePositionAndOrientation(obj.body, [10.0, 10.0, -10.0], orientation)
    try:
        yield
    finally:
        scene.client.resetBasePositionAndOrientation(obj.body, position, orientation)


def _run(cfg: EpisodeConfig, task: TaskSpec, rng: np.random.Generator, result: EpisodeResult, scene, recorder: EpisodeRecorder) -> EpisodeResult:
    from useek.sim.panda import Panda

    panda = Panda(scene, cfg.execution)
    demos = _demos(scene, task, cfg)
    poses = None
    for skipped, model_id in enumerate((cfg.instance_model, *cfg.spare_models)):
        same_target = cfg.target_model == cfg.instance_model
        candidate = replace(cfg, instance_model=model_id, target_model=model_id if same_target else cfg.target_model)
        try:
            poses = _poses(scene, panda, task, candidate, rng)
        except InfeasibleEpisode as exc:
            result.pose_draws += cfg.max_pose_draws
            result.failure = f"infeasible ({model_id}: {exc})"
            continue
        cfg = candidate
        result.instance, result.failure, result.skipped_instances = model_id, None, skipped
        result.pose_draws += poses.draws
        break
    if poses is None:
        return result
    sensing = np.random.default_rng([cfg.seed, cfg.episode, 1])
    from useek.perception.segmentation import SceneError

    obj = _add_instance(scene, cfg, cfg.instance_model, poses.initial[:3, :3], lambda lift: poses.initial[:3, 3])
    target = None
    try:
        cloud = _observe(scene, obj.body, cfg, sensing, poses.initial[:3, 3])
        recorder.snap(scene, "initial pose (held by a support)")
        target = _add_instance(scene, cfg, cfg.target_model, poses.target[:3, :3], lambda lift: poses.target[:3, 3])
        with _set_aside(scene, obj, cfg.perception == "scene"):
            target_cloud = _observe(scene, target.body, cfg, sensing, poses.target[:3, 3])
    except SceneError as exc:  # the scene path found no object (--perception scene)
        result.failure = f"perception ({exc})"
        return result
    target_truth = target.world_keypoints(scene.client)
    target_surface = target.world_surface(scene.client)
    scene.release(target)
    scene.client.removeBody(target.body)

    intended = dict(ground_truth_picks(task.grasps, obj.world_keypoints(scene.client), poses.initial[:3, :3]))
    if cfg.observations is not None:
        surfaces = (obj.world_surface(scene.client), target_surface)
        save_observations(Path(cfg.observations), cfg, demos, (cloud, target_cloud), surfaces, (poses.initial, poses.target), intended)
    grasp = _choose_grasp(panda, scene, demos, obj, cloud, target_cloud, target_truth, intended, result, np.random.default_rng([cfg.seed, cfg.episode, 2]))
    if grasp is None:
        return result
    result.demo, result.candidate = grasp.demo, grasp.candidate
    lifted = _grasp_and_lift(panda, scene, obj, grasp, task, recorder, result)
    if lifted is not None:
        exact_motion = poses.target @ np.linalg.inv(poses.initial) if cfg.target_model == cfg.instance_model else None
        _place_and_score(panda, scene, obj, grasp, lifted, (target_truth, target_surface), task, cfg.category, recorder, result, exact_motion)
    return result


__all__ = ["DemoGrasp", "EpisodeConfig", "EpisodeResult", "grasp_candidates", "run_episode", "save_observations", "score_at_place_pose", "score_placement"]
