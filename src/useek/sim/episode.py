"""One pick-and-place episode, as the robot's day: observe, choose the grasp, approach, close and
lift, look again, carry, correct, lower, release, score. Each stage is a short function of its own
module; this one holds the episode's config and result and runs the stages in order, in a fresh
headless scene:

1. the demo (:mod:`useek.sim.demos`): the demo object observed upright, one method per scripted
   demo grasp (cached per process);
2. poses (:mod:`useek.sim.instances`): initial and target poses drawn (seeded) until the
   ground-truth grasp is executable there (:mod:`useek.sim.feasibility`); an instance with none
   gives its episode to a spare;
3. observe (:mod:`useek.sim.observation`): the instance at its initial pose on a support, and the
   target instance at the target pose (observed, then removed);
4. choose the grasp and lift (:mod:`useek.sim.grasping`): the first executable candidate of every
   demo's transferred grasp, its half-turn twin and their perturbations; approach, close, release
   the support, lift: grasp success;
5. place (:mod:`useek.sim.placing`): under the executed protocol, look at the held object again
   and correct the place (closed loop, on by default), carry it to the pre-place pose, look once
   more, lower it and score its ground-truth frame against the target's
   (:mod:`useek.sim.scoring`); under the ``teleport`` protocol, put it at the commanded place in
   the commanded relation and score it there.

Diagnostics that no method reads are recorded on the way: the transferred pick's offset from the
instance's ground-truth grasp, the commanded place's from the exact one, the slip in the hand and
what the looks saw.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from useek.checks import check_fields
from useek.sim.cameras import CameraSettings
from useek.sim.demos import DEMO_POSITION, DemoGrasp, demo_cache_key, demo_grasps
from useek.sim.episode_recorder import EpisodeRecorder
from useek.sim.feasibility import InfeasibleEpisode, ground_truth_picks
from useek.sim.grasping import choose_grasp, grasp_and_lift, grasp_candidates
from useek.sim.instances import add_at, draw_poses, set_aside
from useek.sim.observation import observe, save_observations
from useek.sim.placing import PROTOCOLS, PlaceStage, place_and_score, teleport_and_score
from useek.sim.scoring import score_at_place_pose, score_placement
from useek.sim.settings import ExecutionSettings
from useek.sim.tasks import TaskSpec, task_spec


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
    protocol: str = "executed"  # "executed" (the arm places it) or "teleport" (NDF's: put at the commanded place)
    record_look: str | None = None  # a folder: the first look at the held object as frames + joint state (for useek place)
    rerun: str | None = None  # a .rrd file: the episode as a Rerun recording (clouds, hand path, stages)

    def __post_init__(self) -> None:
        check_fields(self)
        from useek.sim.recording import PERCEPTIONS

        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")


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
    centring_shift_m: float | None = None  # how far centre_grasps moved the transferred grasp along its closing axis
    pick_offset_local: list | None = None  # that pick in the ground-truth grasp's frame: x, y (closing), z (approach) m, rotation vector rad
    # the commanded place pose against the place that moves the object exactly from its initial
    # to its target pose with the executed pick: the method's place error before any slip (None:
    # no place computed, or a target instance other than the picked one)
    place_offset_m: float | None = None
    place_offset_rad: float | None = None
    # the closed loop: the looks at the held object ({"look", "points", "seconds", "moved_m",
    # "moved_rad", "corrected"} or {"look", "error"}), their inference time, the relation the
    # executed place used ("grasp": open loop; "lifted", "pre-place": that look's; "teleported"),
    # and the executed place against the exact one for the object's true relation in the hand
    # before the descent (None: not measured)
    protocol: str = "executed"
    closed_loop: bool = True
    looks: list = field(default_factory=list)
    reperception_s: float = 0.0
    place_source: str | None = None
    final_place_offset_m: float | None = None
    final_place_offset_rad: float | None = None
    # the first look rendered again with the robot out of sight: the fraction of the object's
    # points the robot hid, and how far that moved the frame and (keypoint methods) the keypoints
    occlusion_hidden: float | None = None
    occlusion_frame_m: float | None = None
    occlusion_frame_rad: float | None = None
    occlusion_keypoint_m: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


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
    result = EpisodeResult(cfg.episode, cfg.instance_model, protocol=cfg.protocol, closed_loop=cfg.execution.closed_loop.enabled and cfg.protocol == "executed")
    recorder = EpisodeRecorder(cfg.record, rerun=cfg.rerun)
    with Scene(cfg.seed, cfg.execution.contact) as scene:
        recorder.attach(scene)
        try:
            return _run(cfg, task, rng, result, scene, recorder)
        finally:
            result.wall_s = time.perf_counter() - start
            outcome = "placed on target" if result.overall_success else (result.failure or "")
            recorder.save(f"{cfg.method}, {cfg.instance_model}: {outcome}")


def _feasible_instance(scene, panda, task: TaskSpec, cfg: EpisodeConfig, rng: np.random.Generator, result: EpisodeResult):
    """``(config, poses)`` of the first of the episode's instance and its spares with a feasible
    pose (the config names that instance), or ``(cfg, None)`` with the failure recorded."""
    for skipped, model_id in enumerate((cfg.instance_model, *cfg.spare_models)):
        same_target = cfg.target_model == cfg.instance_model
        candidate = replace(cfg, instance_model=model_id, target_model=model_id if same_target else cfg.target_model)
        try:
            poses = draw_poses(scene, panda, task, candidate, rng)
        except InfeasibleEpisode as exc:
            result.pose_draws += cfg.max_pose_draws
            result.failure = f"infeasible ({model_id}: {exc})"
            continue
        result.instance, result.failure, result.skipped_instances = model_id, None, skipped
        result.pose_draws += poses.draws
        return candidate, poses
    return cfg, None


def _observe_instance_and_target(scene, cfg: EpisodeConfig, poses, sensing: np.random.Generator, recorder, result: EpisodeResult):
    """Put the instance at its initial pose and observe it; put the target instance at the target
    pose, observe it (the instance out of view for the scene path) and remove it. ``(object,
    cloud, target cloud, target keypoints, target surface)``, or None (perception failure set)."""
    from useek.perception.segmentation import SceneError

    obj = add_at(scene, cfg, cfg.instance_model, poses.initial)
    try:
        cloud = observe(scene, obj.body, cfg, sensing, poses.initial[:3, 3])
        recorder.snap(scene, "initial pose (held by a support)")
        target = add_at(scene, cfg, cfg.target_model, poses.target)
        with set_aside(scene.client, obj.body, active=cfg.perception == "scene"):
            target_cloud = observe(scene, target.body, cfg, sensing, poses.target[:3, 3])
    except SceneError as exc:  # the scene path found no object (--perception scene)
        result.failure = f"perception ({exc})"
        return None
    truth, surface = target.world_keypoints(scene.client), target.world_surface(scene.client)
    scene.release(target)
    scene.client.removeBody(target.body)
    return obj, cloud, target_cloud, truth, surface


def _run(cfg: EpisodeConfig, task: TaskSpec, rng: np.random.Generator, result: EpisodeResult, scene, recorder: EpisodeRecorder) -> EpisodeResult:
    from useek.sim.panda import Panda

    panda = Panda(scene, cfg.execution)
    recorder.robot(panda)
    demos = demo_grasps(scene, task, cfg)
    cfg, poses = _feasible_instance(scene, panda, task, cfg, rng, result)
    if poses is None:
        return result
    seen = _observe_instance_and_target(scene, cfg, poses, np.random.default_rng([cfg.seed, cfg.episode, 1]), recorder, result)
    if seen is None:
        return result
    obj, cloud, target_cloud, target_truth, target_surface = seen
    intended = dict(ground_truth_picks(task.grasps, obj.world_keypoints(scene.client), poses.initial[:3, :3]))
    if cfg.observations is not None:
        surfaces = (obj.world_surface(scene.client), target_surface)
        save_observations(Path(cfg.observations), cfg, demos, (cloud, target_cloud), surfaces, (poses.initial, poses.target), intended)
    grasp = choose_grasp(
        panda, scene, demos, obj, cloud, target_cloud, target_truth, intended, result, np.random.default_rng([cfg.seed, cfg.episode, 2]), task.centre_grasps
    )
    if grasp is None:
        return result
    result.demo, result.candidate = grasp.demo, grasp.candidate
    lifted = grasp_and_lift(panda, scene, obj, grasp, task.lift, task.success_lift, recorder, result)
    if lifted is None:
        return result
    stage = PlaceStage(
        panda, scene, obj, cfg, task, recorder, result, (target_truth, target_surface), target_cloud,
        poses.target if cfg.target_model == cfg.instance_model else None, np.asarray(cloud, dtype=np.float64), (cfg.seed, cfg.episode, 3),
    )
    (teleport_and_score if cfg.protocol == "teleport" else place_and_score)(stage, grasp, lifted)
    return result


__all__ = [
    "DEMO_POSITION", "DemoGrasp", "EpisodeConfig", "EpisodeResult", "demo_cache_key", "grasp_candidates", "register_user_files", "run_episode",
    "save_observations", "score_at_place_pose", "score_placement",
]
