"""Task definitions: the scripted demo grasps, how initial and target poses are drawn, and the
success thresholds. Pure numpy (poses are 4x4 ``world_T_object``; world z is up; object frames
are the canonical ShapeNet frames, y up). The tasks themselves are data: the shipped
``tasks.yaml``, plus any user file given to :func:`register_tasks`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from useek.geometry.transforms import make_transform, random_rotation

#: Canonical (y up) -> world (z up) for an object standing upright.
UPRIGHT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
#: A knife lying flat on the table: blade axis (canonical y) along world x, its flat normal
#: (canonical x) up, the spine (canonical +z) toward world +y.
LYING = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
#: A knife ready to chop: blade axis along world -x, the edge (canonical -z) down, its flat
#: normal (the grasp's approach side) toward world +y, i.e. toward the robot's centre line for
#: targets at negative y.
CHOPPING = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
#: Initial-pose kinds: any rotation (held by a support), a base pose turned about world z, or
#: that tilted by up to ``max_tilt`` about a random horizontal axis.
POSE_KINDS = ("random", "yaw", "tilted")


def yaw(angle: float) -> np.ndarray:
    """Rotation about world z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class GraspSpec:
    """A scripted demo grasp in the demo object's canonical frame: the gripper centre at
    ``fraction`` of the way from the mean of keypoints ``start`` to the mean of ``end`` (plus
    ``offset``, canonical metres), moving along canonical ``approach``, the fingers closing along
    canonical ``close_axis`` (orthogonalised against the approach)."""

    name: str
    start: tuple[int, ...]
    end: tuple[int, ...]
    fraction: float
    approach: tuple[float, float, float] = (0.0, -1.0, 0.0)
    close_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, eq=False)
class TaskSpec:
    """One manipulation task of the benchmark.

    Attributes:
        demo_rotation: the demo object's rotation (the grasps are scripted for it).
        initial: ``random`` (Haar-random rotation, held by a support), ``yaw`` (``initial_base``
            turned by a random angle about world z) or ``tilted`` (that, tilted by up to
            ``max_tilt`` about a random horizontal axis).
        target_base: the target rotation before its random yaw (within ``target_yaw``).
        lift, success_lift: how far the grasped object is lifted, and the least lift that counts
            as a grasp success.
        position_tolerance, angle_tolerance: overall success (metres; radians per rotational
            degree of freedom).
        centre_grasps: re-centre transferred grasps between the fingers as the demo's was
            (:mod:`useek.manipulation.refinement`): for a grasp on a bar-like part (a neck, a
            fuselage, a mug's body), not one next to a wider part that the fingers' slab would
            also see (a knife's handle by the blade).
    """

    category: str
    grasps: tuple[GraspSpec, ...]
    demo_rotation: np.ndarray = field(default_factory=UPRIGHT.copy)
    initial: str = "random"
    initial_base: np.ndarray = field(default_factory=UPRIGHT.copy)
    max_tilt: float = np.pi / 4
    initial_clearance: tuple[float, float] = (0.04, 0.12)
    position_low: tuple[float, float] = (0.45, -0.2)
    position_high: tuple[float, float] = (0.6, 0.2)
    target_base: np.ndarray = field(default_factory=UPRIGHT.copy)
    target_yaw: float = np.pi / 4
    target_low: tuple[float, float, float] = (0.35, -0.35, 0.2)
    target_high: tuple[float, float, float] = (0.55, -0.2, 0.3)
    lift: float = 0.15
    success_lift: float = 0.10
    position_tolerance: float = 0.05
    angle_tolerance: float = 0.2
    centre_grasps: bool = False

    def __post_init__(self) -> None:
        if self.initial not in POSE_KINDS:
            raise ValueError(f"initial must be one of {POSE_KINDS}, got {self.initial!r}")

    def initial_rotation(self, rng: np.random.Generator) -> np.ndarray:
        if self.initial == "random":
            return random_rotation(rng)
        R = yaw(rng.uniform(-np.pi, np.pi)) @ self.initial_base
        if self.initial == "tilted":
            from useek.geometry.transforms import axis_angle_to_matrix

            heading = rng.uniform(-np.pi, np.pi)
            R = axis_angle_to_matrix(np.array([np.cos(heading), np.sin(heading), 0.0]), rng.uniform(0.0, self.max_tilt)) @ R
        return R

    def initial_position(self, rng: np.random.Generator, lift: float) -> np.ndarray:
        """A position in the workspace box at ``lift`` (the height that puts the lowest point on
        the table) plus a random clearance."""
        xy = rng.uniform(self.position_low, self.position_high)
        return np.array([xy[0], xy[1], lift + rng.uniform(*self.initial_clearance)])

    def target_pose(self, rng: np.random.Generator) -> np.ndarray:
        """The target pose: ``target_base`` turned by a random yaw, in the target box."""
        R = yaw(rng.uniform(-self.target_yaw, self.target_yaw)) @ self.target_base
        return make_transform(R, rng.uniform(self.target_low, self.target_high))

    def demo_place_pose(self) -> np.ndarray:
        """Where a demonstrator puts the demo object to show the place (methods that learn the
        place from a demonstration, ``ndf-place-demo``): ``target_base`` without yaw, at the
        centre of the target box. A target pose like any other, and the same for every episode."""
        return make_transform(self.target_base, (np.asarray(self.target_low) + np.asarray(self.target_high)) / 2)


TASKS_FILE = Path(__file__).with_name("tasks.yaml")
#: Rotations a task file may name instead of writing a 3x3 list.
NAMED_ROTATIONS = {"upright": UPRIGHT, "lying": LYING, "chopping": CHOPPING}
_ROTATION_FIELDS = ("demo_rotation", "initial_base", "target_base")
_VECTOR_FIELDS = {"initial_clearance": 2, "position_low": 2, "position_high": 2, "target_low": 3, "target_high": 3}
_SCALAR_FIELDS = ("max_tilt", "target_yaw", "lift", "success_lift", "position_tolerance", "angle_tolerance")
_GRASP_VECTORS = ("approach", "close_axis", "offset")


def _numbers(value: Any, length: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != length or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ValueError(f"{where}: expected a list of {length} numbers, got {value!r}")
    if not all(np.isfinite(value)):
        raise ValueError(f"{where}: values must be finite, got {value!r}")
    return tuple(float(v) for v in value)


def _ids(value: Any, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value):
        raise ValueError(f"{where}: expected a non-empty list of keypoint ids (integers >= 0), got {value!r}")
    return tuple(value)


def _rotation(value: Any, where: str) -> np.ndarray:
    if isinstance(value, str):
        if value not in NAMED_ROTATIONS:
            raise ValueError(f"{where}: unknown rotation {value!r}; named ones: {', '.join(NAMED_ROTATIONS)}")
        return NAMED_ROTATIONS[value].copy()
    R = np.asarray(value, dtype=np.float64) if isinstance(value, list) else np.zeros(0)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or not np.isclose(np.linalg.det(R), 1.0, atol=1e-6):
        raise ValueError(f"{where}: expected a rotation name or a 3x3 rotation matrix (orthonormal, det +1), got {value!r}")
    return R


def _grasp(d: Any, where: str) -> GraspSpec:
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a mapping, got {d!r}")
    unknown = set(d) - {"name", "start", "end", "fraction", *_GRASP_VECTORS}
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}")
    missing = [k for k in ("name", "start", "end", "fraction") if k not in d]
    if missing:
        raise ValueError(f"{where}: missing {missing}")
    fraction = d["fraction"]
    if not isinstance(fraction, (int, float)) or isinstance(fraction, bool) or not np.isfinite(fraction):
        raise ValueError(f"{where}.fraction: expected a number, got {fraction!r}")
    vectors = {k: _numbers(d[k], 3, f"{where}.{k}") for k in _GRASP_VECTORS if k in d}
    for k in ("approach", "close_axis"):
        if k in vectors and np.linalg.norm(vectors[k]) < 1e-9:
            raise ValueError(f"{where}.{k}: must not be the zero vector")
    return GraspSpec(str(d["name"]), _ids(d["start"], f"{where}.start"), _ids(d["end"], f"{where}.end"), float(fraction), **vectors)


def parse_task(category: str, d: Any, source: str = "task") -> TaskSpec:
    """One task from its mapping in a task file (see ``tasks.yaml``).

    Raises:
        ValueError: a malformed field, named with the category and the source.
    """
    where = f"{source}: {category}"
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a mapping, got {d!r}")
    known = {"grasps", "initial", "centre_grasps", *_ROTATION_FIELDS, *_VECTOR_FIELDS, *_SCALAR_FIELDS}
    unknown = set(d) - known
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; known: {', '.join(sorted(known))}")
    grasps = d.get("grasps")
    if not isinstance(grasps, list) or not grasps:
        raise ValueError(f"{where}.grasps: expected a non-empty list of grasps")
    fields: dict[str, Any] = {k: _rotation(d[k], f"{where}.{k}") for k in _ROTATION_FIELDS if k in d}
    fields.update({k: _numbers(d[k], n, f"{where}.{k}") for k, n in _VECTOR_FIELDS.items() if k in d})
    for k in _SCALAR_FIELDS:
        if k in d:
            fields[k] = _numbers([d[k]], 1, f"{where}.{k}")[0]
    if "initial" in d:
        fields["initial"] = str(d["initial"])
    if "centre_grasps" in d:
        if not isinstance(d["centre_grasps"], bool):
            raise ValueError(f"{where}.centre_grasps: expected true or false, got {d['centre_grasps']!r}")
        fields["centre_grasps"] = d["centre_grasps"]
    try:
        return TaskSpec(category, tuple(_grasp(g, f"{where}.grasps[{i}]") for i, g in enumerate(grasps)), **fields)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def load_tasks(path: str | Path = TASKS_FILE) -> dict[str, TaskSpec]:
    """Every task of a task file (default: the shipped ``tasks.yaml``).

    Raises:
        FileNotFoundError, ValueError: a missing file, or a malformed task (named).
    """
    from useek.io import read_yaml_mapping

    return {str(c): parse_task(str(c), d, str(path)) for c, d in read_yaml_mapping(path, "categories to tasks").items()}


TASKS: dict[str, TaskSpec] = load_tasks()


def register_tasks(path: str | Path) -> list[str]:
    """Add (or override) the tasks of a user's task file; returns the categories it declares."""
    tasks = load_tasks(path)
    TASKS.update(tasks)
    return sorted(tasks)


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
    whose rotation is ``object_rotation``."""
    a = np.mean([world_keypoints[i] for i in grasp.start], axis=0)
    b = np.mean([world_keypoints[i] for i in grasp.end], axis=0)
    R = np.asarray(object_rotation, dtype=np.float64)
    centre = a + grasp.fraction * (b - a) + R @ np.asarray(grasp.offset, dtype=np.float64)
    z = R @ np.asarray(grasp.approach, dtype=np.float64)
    z /= np.linalg.norm(z)
    y = R @ np.asarray(grasp.close_axis, dtype=np.float64)
    y = y - (y @ z) * z
    y /= np.linalg.norm(y)
    return make_transform(np.stack([np.cross(y, z), y, z], axis=1), centre)


def rotation_errors(achieved: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Absolute xyz Euler angles (3,) of ``target^-1 achieved``: the error per rotational degree
    of freedom."""
    from scipy.spatial.transform import Rotation

    rel = np.asarray(target)[:3, :3].T @ np.asarray(achieved)[:3, :3]
    return np.abs(Rotation.from_matrix(rel).as_euler("xyz"))


__all__ = ["CHOPPING", "LYING", "NAMED_ROTATIONS", "GraspSpec", "TASKS", "TASKS_FILE", "TaskSpec", "UPRIGHT", "demo_gripper_pose", "load_tasks", "parse_task", "register_tasks", "rotation_errors", "task_spec", "yaw"]
