"""Task definitions: the scripted demo grasps, how initial and target poses are drawn, and the
success thresholds. Pure numpy (poses are 4x4 ``world_T_object``; world z is up; object frames
are the canonical ShapeNet frames, y up)."""

from __future__ import annotations

from dataclasses import dataclass, field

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


TASKS: dict[str, TaskSpec] = {
    # the paper's two airplane demos: a grasp on the fuselage ahead of the wings and one behind
    # them, from above; any initial pose, placed upright at a target
    "airplane": TaskSpec("airplane", (GraspSpec("front", (0,), (2,), 0.15), GraspSpec("rear", (0,), (2,), 0.72))),
    # guitar: from one stand to another (upright, any heading), held by the neck from the front
    # (the neck sits on the front face of the body: the grasp centre is 12 mm in front of the
    # joint-head keypoint line)
    "guitar": TaskSpec(
        "guitar",
        (GraspSpec("neck", (1,), (0,), 0.45, approach=(0.0, 0.0, 1.0), offset=(0.0, 0.0, 0.012)),),
        initial="yaw",
        initial_clearance=(0.05, 0.08),
        target_low=(0.35, -0.35, 0.12),
        target_high=(0.5, -0.2, 0.16),
    ),
    # knife: picked from the table by the handle, from above; placed blade-down to chop
    "knife": TaskSpec(
        "knife",
        (GraspSpec("handle", (1,), (0,), 0.22, approach=(-1.0, 0.0, 0.0), close_axis=(0.0, 0.0, 1.0)),),
        demo_rotation=LYING,
        initial="yaw",
        initial_base=LYING,
        initial_clearance=(0.01, 0.02),
        target_base=CHOPPING,
        target_low=(0.4, -0.3, 0.12),
        target_high=(0.55, -0.15, 0.18),
    ),
    # mug (beyond the paper): the body grasped across its diameter from the side opposite the
    # handle, from poses tilted up to 45 degrees; placed upright (a pinch at the rim let the mug
    # swing about the fingers in 8 of 8 oracle trials)
    "mug": TaskSpec(
        "mug",
        (GraspSpec("body", (4, 6), (0, 2), 0.5, approach=(0.0, 0.0, -1.0)),),
        initial="tilted",
        target_low=(0.4, -0.3, 0.06),
        target_high=(0.55, -0.15, 0.1),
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


__all__ = ["CHOPPING", "LYING", "GraspSpec", "TASKS", "TaskSpec", "UPRIGHT", "demo_gripper_pose", "rotation_errors", "task_spec", "yaw"]
