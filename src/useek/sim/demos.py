"""The episode's demonstration: the demo object observed in its demo pose, one scripted demo grasp
per grasp of the task, and the method built from each (cached per process: every episode of a run
shares the demo). A method that learns the place from a demonstration (``ndf-place-demo``) also
sees the demo object at the task's demo place pose, the demo gripper carried with it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.manipulation.frames import frame_rule
from useek.sim.instances import add_instance
from useek.sim.methods import FrameMethod, build_frame_method, needs_place_demo
from useek.sim.observation import observe
from useek.sim.tasks import TaskSpec, demo_gripper_pose

#: Where the demo object stands (world, m); its lowest point on the table.
DEMO_POSITION = (0.5, 0.25, 0.0)


@dataclass(frozen=True)
class DemoGrasp:
    """One scripted demo grasp, the demo cloud and gripper pose it was built from (world frame)
    and the method built from them."""

    name: str
    method: FrameMethod
    cloud: np.ndarray
    gripper: np.ndarray
    place: tuple[np.ndarray, np.ndarray] | None = None  # (cloud, gripper) of the place demonstration
    keypoints: dict | None = None  # the demo object's annotated keypoints (world), which name a detector's channels

    @property
    def closing_offset(self) -> float | None:
        """The demo grasp's offset from the middle of the part between its fingers
        (:func:`useek.manipulation.refinement.closing_offset`)."""
        from useek.manipulation.refinement import closing_offset

        return closing_offset(self.cloud, self.gripper)


_DEMO_CACHE: dict[tuple, list[DemoGrasp]] = {}


#: The fields of an episode's config that are the episode's own (its instance, target, poses,
#: outputs and scoring): every other field, a new one included, is part of the demo's cache key.
EPISODE_OWN_FIELDS = frozenset(
    {"instance_model", "target_model", "episode", "record", "observations", "record_look", "rerun", "all_poses", "max_pose_draws", "spare_models", "protocol"}
)


def demo_cache_key(cfg) -> tuple:
    """What the demo of an episode (an :class:`~useek.sim.episode.EpisodeConfig`) depends on:
    every field of the config but :data:`EPISODE_OWN_FIELDS`, so that episodes run in one process
    with another task file, object set, model or setting never reuse a demo made for the first,
    and a field added later is in the key unless it is declared the episode's own."""
    from dataclasses import fields

    return tuple((f.name, getattr(cfg, f.name)) for f in fields(cfg) if f.name not in EPISODE_OWN_FIELDS)


def demo_grasps(scene, task: TaskSpec, cfg) -> list[DemoGrasp]:
    """One :class:`DemoGrasp` per scripted demo grasp of the task (cached per process under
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
        out.append(DemoGrasp(grasp.name, method, cloud, gripper, place, truth))
    _DEMO_CACHE[key] = out
    return out


def _observe_demo(scene, cfg, rotation: np.ndarray, position_for_lift, view: int) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """Put the demo object with ``rotation`` at ``position_for_lift(lift)``, observe it (the
    sensing stream of demo view ``view``), remove it: its camera cloud and ground-truth keypoints."""
    demo = add_instance(scene, cfg, cfg.demo_model, rotation, position_for_lift, cfg.demo_declared)
    position = np.asarray(scene.client.getBasePositionAndOrientation(demo.body)[0])
    cloud = observe(scene, demo.body, cfg, np.random.default_rng([cfg.seed, 10**6 + view]), position)
    truth = demo.world_keypoints(scene.client)
    scene.release(demo)
    scene.client.removeBody(demo.body)
    return cloud, truth


__all__ = ["DEMO_POSITION", "EPISODE_OWN_FIELDS", "DemoGrasp", "demo_cache_key", "demo_grasps"]
