"""Objects of an episode in the scene: procedural or declared instances put on the table, the
episode's feasible initial and target poses, and setting an object out of the cameras' view."""

from __future__ import annotations

from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import numpy as np

from useek.geometry.transforms import make_transform
from useek.sim.feasibility import EpisodePoses, sample_feasible_poses
from useek.sim.tasks import TaskSpec


def add_instance(scene, cfg, model_id: str, rotation: np.ndarray, position_for_lift, declared: bool | None = None):
    """Put an object (procedural, or declared when ``declared``, by default when
    ``cfg.scanned_root`` is set) with ``rotation`` at ``position_for_lift(lift)``, where ``lift``
    puts its lowest point on the table; it is held there by a support."""
    from useek.sim.scene import lift_for

    declared = cfg.scanned_root is not None if declared is None else declared
    position = position_for_lift(lift_for(vertices_of(cfg, model_id, declared), rotation, clearance=0.0))
    if declared:
        return scene.add_scanned_object(_scanned(cfg.scanned_root, model_id, cfg.scanned_scale, cfg.objects_file), make_transform(rotation, position))
    return scene.add_procedural_object(Path(cfg.data_root), cfg.category, model_id, make_transform(rotation, position))


def add_at(scene, cfg, model_id: str, pose: np.ndarray):
    """Put an instance at ``pose`` (4x4, world_T_object), held by a support."""
    return add_instance(scene, cfg, model_id, pose[:3, :3], lambda lift: pose[:3, 3])


@lru_cache(maxsize=32)
def _scanned(root: str, name: str, scale: float, objects_file: str | None = None):
    """A declared object, loaded once per process (every episode of a run reuses it)."""
    from useek.sim.scanned import load_scanned

    return load_scanned(root, name, scale, objects_file)


def vertices_of(cfg, model_id: str, declared: bool | None = None) -> np.ndarray:
    """The mesh vertices of an object in its body frame (for the lift onto the table)."""
    from useek.sim.scene import procedural_vertices

    if cfg.scanned_root is not None if declared is None else declared:
        return np.asarray(_scanned(cfg.scanned_root, model_id, cfg.scanned_scale, cfg.objects_file).vertices)
    return procedural_vertices(Path(cfg.data_root), cfg.category, model_id)


def draw_poses(scene, panda, task: TaskSpec, cfg, rng: np.random.Generator) -> EpisodePoses:
    """The episode's initial and target poses (see :mod:`useek.sim.feasibility`).

    Raises:
        InfeasibleEpisode: no feasible draw within ``cfg.max_pose_draws``.
    """
    from useek.sim.scene import lift_for

    lowest = vertices_of(cfg, cfg.instance_model)

    def draw_initial(r: np.random.Generator) -> np.ndarray:
        R = task.initial_rotation(r)
        return make_transform(R, task.initial_position(r, lift_for(lowest, R, clearance=0.0)))

    def clearance(pose: np.ndarray) -> float:  # the lowest point's height at a target pose
        return float(pose[2, 3] - lift_for(lowest, pose[:3, :3], clearance=0.0))

    s = panda.settings
    return sample_feasible_poses(
        scene, panda, task.grasps, draw_initial, task.target_pose, lambda pose: add_at(scene, cfg, cfg.instance_model, pose), rng,
        s.approach_distance, s.place_clearance, cfg.max_pose_draws, check=not cfg.all_poses, target_clearance=clearance,
    )


@contextmanager
def set_aside(client, body: int, active: bool = True):
    """With ``active``, move ``body`` far out of the cameras' view and back. No simulation step
    runs in between, so nothing else moves."""
    if not active:
        yield
        return
    position, orientation = client.getBasePositionAndOrientation(body)
    client.resetBasePositionAndOrientation(body, [10.0, 10.0, -10.0], orientation)
    try:
        yield
    finally:
        client.resetBasePositionAndOrientation(body, position, orientation)


__all__ = ["add_at", "add_instance", "draw_poses", "set_aside", "vertices_of"]
