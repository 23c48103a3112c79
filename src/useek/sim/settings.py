"""Execution settings of a pick-and-place episode, in one typed, picklable object.

Every number that decides how the Panda executes a transferred grasp lives here: the approach
and place clearances, the straight-line (Cartesian) step, the finger force and the contact
model, how long the fingers close and the arm settles, the grasp candidates tried, and the IK
and planner settings. Episodes carry one of these (``EpisodeConfig.execution``), so an A/B run
of two contact models is two settings objects, not a source edit.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from useek.checks import check_fields
from useek.sim.planner import PlannerSettings


def _positive(settings, kind: str, names) -> None:
    for name in names:
        if not getattr(settings, name) > 0:
            raise ValueError(f"{kind} setting {name} must be positive, got {getattr(settings, name)}")


def _at_least_zero(settings, kind: str, names) -> None:
    for name in names:
        if getattr(settings, name) < 0:
            raise ValueError(f"{kind} setting {name} must be >= 0, got {getattr(settings, name)}")


@dataclass(frozen=True)
class IKSettings:
    """Inverse-kinematics tolerances and restarts.

    Attributes:
        position_tolerance, angle_tolerance: how close forward kinematics must put the hand.
        restarts: seeds tried (the given seed, the current joints, the rest pose, then random
            configurations); every converged, collision-free solution is kept and the one
            nearest the reference configuration is returned.
        iterations: PyBullet solver iterations per refinement.
        seed: seed of the random restarts.
    """

    position_tolerance: float = 0.005
    angle_tolerance: float = 0.03
    restarts: int = 8
    iterations: int = 200
    seed: int = 0

    def __post_init__(self) -> None:
        check_fields(self)
        _positive(self, "IK", ("position_tolerance", "angle_tolerance", "restarts", "iterations"))


@dataclass(frozen=True)
class ContactSettings:
    """The grasp's contact model (PyBullet friction coefficients are combined by product).

    Attributes:
        finger_force: newtons each finger motor may apply while closed.
        finger_lateral_friction, finger_spinning_friction, finger_rolling_friction: the finger
            pads (rubber-like: spinning friction resists the object pivoting about the finger
            axis).
        object_lateral_friction, object_spinning_friction, object_rolling_friction: every
            manipulated body.
        friction_anchor: PyBullet's friction anchors, which keep a static contact from
            drifting tangentially over many steps.
    """

    finger_force: float = 60.0
    finger_lateral_friction: float = 1.5
    finger_spinning_friction: float = 1.0
    finger_rolling_friction: float = 0.0
    object_lateral_friction: float = 1.2
    object_spinning_friction: float = 0.05
    object_rolling_friction: float = 0.0001
    friction_anchor: bool = True

    def __post_init__(self) -> None:
        check_fields(self)
        _positive(self, "contact", ("finger_force",))
        _at_least_zero(self, "contact", [f.name for f in fields(self) if "friction" in f.name and f.name != "friction_anchor"])


#: The contact model of the benchmark before it was tuned (kept for the slip comparison): a
#: fifth of the finger pads' spinning friction and no friction anchors. Held objects pivoted
#: about the fingers (guitar oracle: median 0.39 rad of rotation in the hand by the place pose).
UNTUNED_CONTACT = ContactSettings(finger_spinning_friction=0.2, friction_anchor=False)


#: Which cameras look at the held object: the task's four table-corner cameras, or four cameras
#: aimed at the object in the hand (as EDF re-observes the grasped object).
IN_HAND_CAMERAS = ("task", "hand")
#: How a look estimates the held object's frame (see ClosedLoopSettings.estimate).
IN_HAND_ESTIMATES = ("detect", "track")


@dataclass(frozen=True)
class ClosedLoopSettings:
    """Looking at the object again once it is held, and correcting the place from what is seen
    (:mod:`useek.manipulation.correction`).

    Attributes:
        enabled: look and correct (False: the open-loop place of the commanded grasp).
        cameras: ``task`` (the table-corner cameras) or ``hand`` (cameras aimed at the centre the
            robot expects the held object at).
        estimate: how a look finds the object's frame in the hand: ``detect`` (the method's own
            perception on the in-hand cloud) or ``track`` (the cloud seen before the grasp,
            carried by the relation the place assumes, registered onto the in-hand cloud by
            trimmed ICP: the frame found before the grasp, moved by the slip measured).
        camera_distance: the least distance of the hand cameras from that centre (m); they stand
            farther from a larger object, so that all of it is in view (its radius, from the
            cloud seen before the grasp, fills at most 80 % of half the field of view).
        tolerance_m, tolerance_rad: a look corrects the place only when the object's observed
            relation to the hand differs from the one the place assumes by more than this.
        max_slip_m, max_slip_rad: a look that sees the object moved in the hand by more than this
            since the grasp is taken for a perception error (the fingers still hold it) and
            leaves the place as it was.
        pre_place_look: look once more at the pre-place pose, before the straight descent.
        margin: inflation of the robot's collision parts in the self-filter (m).
        measure_occlusion: a diagnostic of the first look (read by no method): the same view
            rendered with the robot out of sight, to tell how much the fingers change the
            keypoints and the frame.
    """

    enabled: bool = True
    cameras: str = "hand"
    estimate: str = "detect"
    camera_distance: float = 0.6
    tolerance_m: float = 0.005
    tolerance_rad: float = 0.03
    max_slip_m: float = 0.1
    max_slip_rad: float = 2.0
    pre_place_look: bool = True
    margin: float = 0.01
    measure_occlusion: bool = True

    def __post_init__(self) -> None:
        check_fields(self)
        if self.cameras not in IN_HAND_CAMERAS:
            raise ValueError(f"closed-loop cameras must be one of {IN_HAND_CAMERAS}, got {self.cameras!r}")
        if self.estimate not in IN_HAND_ESTIMATES:
            raise ValueError(f"closed-loop estimate must be one of {IN_HAND_ESTIMATES}, got {self.estimate!r}")
        _positive(self, "closed-loop", ("camera_distance",))
        _at_least_zero(self, "closed-loop", ("tolerance_m", "tolerance_rad", "margin", "max_slip_m", "max_slip_rad"))


#: The open loop: the place computed once, from the commanded grasp (the benchmark before the loop).
OPEN_LOOP = ClosedLoopSettings(enabled=False)


@dataclass(frozen=True)
class ExecutionSettings:
    """How an episode executes a grasp and a place.

    Attributes:
        approach_distance: pre-grasp back-off along the hand's approach axis (m).
        place_clearance: the pre-place pose is this far above the place pose (m).
        cartesian_step, cartesian_angle_step: largest step between the IK waypoints of a
            straight-line move (m, rad).
        max_joint_step: largest joint change between two such waypoints (rad); a bigger one
            means the IK jumped to another branch and the move is refused.
        arm_force: newtons (newton-metres) of each arm joint motor.
        joint_step: largest joint change (rad, max norm) between two position targets.
        steps_per_waypoint, carry_steps_per_waypoint: simulation steps per position target with
            the hand empty, and while it holds the object (lift, carry, descent): a slower carry
            loads the grasp less (inertia turns a long object about the fingers).
        close_steps, settle_steps: simulation steps to close the fingers, and to let the arm
            settle after a move.
        grasp_perturbations: seeded small variations of each transferred grasp (and its
            half-turn twin) tried when neither is executable.
        perturbation_shift, perturbation_angle: their largest shift along the closing and the
            approach axes (m), and turn about the approach axis (rad).
        centre_grasps: on tasks that ask for it (``TaskSpec.centre_grasps``), shift each
            transferred grasp along its closing axis so that it sits between the fingers as the
            demo's did (:mod:`useek.manipulation.refinement`).
        contact: the finger and object contact model.
        ik, planner: inverse-kinematics and motion-planning settings.
        closed_loop: looking at the held object again and correcting the place.
    """

    approach_distance: float = 0.10
    place_clearance: float = 0.10
    cartesian_step: float = 0.01
    cartesian_angle_step: float = 0.05
    max_joint_step: float = 0.25
    arm_force: float = 240.0
    joint_step: float = 0.02
    steps_per_waypoint: int = 3
    carry_steps_per_waypoint: int = 3
    close_steps: int = 100
    settle_steps: int = 60
    grasp_perturbations: int = 4
    perturbation_shift: float = 0.005
    perturbation_angle: float = 0.087
    centre_grasps: bool = True
    contact: ContactSettings = field(default_factory=ContactSettings)
    ik: IKSettings = field(default_factory=IKSettings)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    closed_loop: ClosedLoopSettings = field(default_factory=ClosedLoopSettings)

    def __post_init__(self) -> None:
        check_fields(self)
        numbers = [f.name for f in fields(self) if isinstance(getattr(self, f.name), (int, float)) and not isinstance(getattr(self, f.name), bool)]
        _at_least_zero(self, "execution", numbers)
        _positive(self, "execution", ("cartesian_step", "cartesian_angle_step", "max_joint_step", "joint_step", "arm_force", "steps_per_waypoint", "carry_steps_per_waypoint"))


__all__ = ["ClosedLoopSettings", "ContactSettings", "ExecutionSettings", "IKSettings", "IN_HAND_CAMERAS", "IN_HAND_ESTIMATES", "OPEN_LOOP", "UNTUNED_CONTACT"]
