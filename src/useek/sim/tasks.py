"""Task definitions: where the demo grasps are, how initial and target poses are drawn, and
the success thresholds. Pure numpy (poses are 4x4 ``world_T_object``; world z is up; object
frames are the canonical ShapeNet frames, y up)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.geometry.transforms import make_transform, random_rotation

#: Canonical (y up) -> world (z up) for an object standing upright.
UPRIGHT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class GraspSpec:
    """A scripted demo grasp, in the demo object's canonical keypoints: the gripper centre at
    ``fraction`` of the way from keypoint ``start`` to keypoint ``end``, approaching along
    world -z (from above the upright demo), the fingers closing along canonical ``close_axis``."""

    name: str
    start: int
    end: int
    fraction: float
    close_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    height: float = 0.0  # offset of the gripper centre along world z from the axis point


@dataclass(frozen=True)
class TaskSpec:
    """One manipulation task of the benchmark."""

    category: str
    grasps: tuple[GraspSpec, ...]
    position_low: tuple[float, float, float] = (0.45, -0.2, 0.04)
    position_high: tuple[float, float, float] = (0.6, 0.2, 0.12)
    target_low: tuple[float, float, float] = (0.35, -0.35, 0.2)
    target_high: tuple[float, float, float] = (0.55, -0.2, 0.3)
    lift: float = 0.15
    success_lift: float = 0.10
    position_tolerance: float = 0.05
    angle_tolerance: float = 0.2
    random_initial_rotation: bool = True

    def initial_rotation(self, rng: np.random.Generator) -> np.ndarray:
        """A Haar-random rotation (any SE(3) pose, held by a support)."""
        return random_rotation(rng) if self.random_initial_rotation else UPRIGHT.copy()

    def initial_position(self, rng: np.random.Generator, lift: float) -> np.ndarray:
        """A position in the workspace box, raised so the object clears the table by ``lift``."""
        p = rng.uniform(self.position_low, self.position_high)
        p[2] += lift
        return p

    def target_pose(self, rng: np.random.Generator) -> np.ndarray:
        """Target pose: upright, random yaw, in the target box."""
        yaw = rng.uniform(-np.pi / 4, np.pi / 4)
        c, s = np.cos(yaw), np.sin(yaw)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return make_transform(Rz @ UPRIGHT, rng.uniform(self.target_low, self.target_high))


TASKS: dict[str, TaskSpec] = {
    # the paper's two airplane demos: a grasp on the fuselage ahead of the wings and one behind them
    "airplane": TaskSpec(
        "airplane",
        (GraspSpec("front", 0, 2, 0.15), GraspSpec("rear", 0, 2, 0.72)),
    ),
}


def task_spec(category: str) -> TaskSpec:
    """The task of ``category``.

    Raises:
        ValueError: no task for this category (the message lists the known ones).
    """
    if category not in TASKS:
        raise ValueError(f"no manipulation task for {category!r}; tasks exist for {', '.join(sorted(TASKS))}")
    return TASKS[category]


def demo_gripper_pose(grasp: GraspSpec, world_keypoints: dict[int, np.ndarray], object_rotation: np.ndarray) -> np.ndarray:
    """The scripted demo gripper pose on an object whose keypoints are ``world_keypoints`` and
    whose rotation is ``object_rotation`` (the demo stands upright)."""
    a, b = world_keypoints[grasp.start], world_keypoints[grasp.end]
    centre = a + grasp.fraction * (b - a) + np.array([0.0, 0.0, grasp.height])
    z = np.array([0.0, 0.0, -1.0])
    y = object_rotation @ np.asarray(grasp.close_axis, dtype=np.float64)
    y = y - (y @ z) * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return make_transform(np.stack([x, y, z], axis=1), centre)


def rotation_errors(achieved: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Absolute xyz Euler angles (3,) of ``target^-1 achieved``: the error per rotational degree
    of freedom."""
    from scipy.spatial.transform import Rotation

    rel = np.asarray(target)[:3, :3].T @ np.asarray(achieved)[:3, :3]
    return np.abs(Rotation.from_matrix(rel).as_euler("xyz"))


__all__ = ["GraspSpec", "TASKS", "TaskSpec", "UPRIGHT", "demo_gripper_pose", "rotation_errors", "task_spec"]
