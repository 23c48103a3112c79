"""The Franka Panda of ``pybullet_data``: inverse kinematics from several seeds checked by forward
kinematics and by collision checks, straight-line (Cartesian) moves, OMPL planning, position-
controlled execution and the parallel gripper.

The end effector is the ``panda_grasptarget`` link: its z axis is the approach direction (out of
the palm, between the fingers) and the fingers close along its y axis.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from useek.geometry.transforms import rotation_angle
from useek.sim.planner import PlanResult, densify, plan_path
from useek.sim.scene import Scene, pose_from_pybullet, pose_to_pybullet
from useek.sim.settings import ExecutionSettings, IKSettings

ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
EE_LINK = 11
HAND_LINKS = (8, 9, 10)
SELF_CHECK_LOW = (0, 1, 2, 3)
REST_POSE = (0.0, -0.5, 0.0, -2.2, 0.0, 1.8, 0.785)
FINGER_OPEN = 0.04
#: How deep (m) the open hand may press into a body it is allowed to touch (the grasped object).
TOUCH_TOLERANCE = 0.003

StateCheck = Callable[[np.ndarray], bool]


class IKError(RuntimeError):
    """No joint configuration reaches the pose within the tolerances, joint limits and collision
    checks, or a straight-line move needs a jump between IK branches."""


def interpolate_poses(start: np.ndarray, goal: np.ndarray, step: float, angle_step: float) -> list[np.ndarray]:
    """Poses on the straight line from ``start`` to ``goal`` (positions linearly, rotations by
    slerp), at most ``step`` metres and ``angle_step`` radians apart; both ends included."""
    from scipy.spatial.transform import Rotation, Slerp

    start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    distance = float(np.linalg.norm(goal[:3, 3] - start[:3, 3]))
    angle = rotation_angle(start[:3, :3].T @ goal[:3, :3])
    n = max(1, int(np.ceil(max(distance / step, angle / angle_step))))
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([start[:3, :3], goal[:3, :3]])))
    ts = np.linspace(0.0, 1.0, n + 1)
    rotations = slerp(ts).as_matrix()
    out = []
    for t, R in zip(ts, rotations):
        pose = np.eye(4)
        pose[:3, :3] = R
        pose[:3, 3] = (1 - t) * start[:3, 3] + t * goal[:3, 3]
        out.append(pose)
    return out


class Panda:
    """A Panda standing on the table at the world origin."""

    def __init__(self, scene: Scene, settings: ExecutionSettings | None = None) -> None:
        self.scene = scene
        self.settings = settings or ExecutionSettings()
        c = scene.client
        self.body = c.loadURDF("franka_panda/panda.urdf", [0, 0, 0], useFixedBase=True)
        info = [c.getJointInfo(self.body, j) for j in ARM_JOINTS]
        self.lower = np.array([i[8] for i in info])
        self.upper = np.array([i[9] for i in info])
        k = self.settings.contact
        for j in FINGER_JOINTS:
            c.changeDynamics(
                self.body, j, lateralFriction=k.finger_lateral_friction, spinningFriction=k.finger_spinning_friction,
                rollingFriction=k.finger_rolling_friction, frictionAnchor=int(k.friction_anchor),
            )
        self.reset(REST_POSE)

    @property
    def client(self):
        return self.scene.client

    # -- state ----------------------------------------------------------------------------------

    def joints(self) -> np.ndarray:
        return np.array([s[0] for s in self.client.getJointStates(self.body, ARM_JOINTS)])

    def reset(self, q: Sequence[float], fingers: float = FINGER_OPEN) -> None:
        """Teleport the arm (no physics) and hold it there."""
        for j, v in zip(ARM_JOINTS, q):
            self.client.resetJointState(self.body, j, float(v))
        for j in FINGER_JOINTS:
            self.client.resetJointState(self.body, j, fingers)
        self._command(q, fingers)

    def joint_state(self):
        """The measured positions of the arm and finger joints, by URDF joint name, as a
        :class:`~useek.robot.state.JointState` (the base at the world origin): what a real
        robot reports, for the perception that needs no simulator."""
        from useek.robot.state import JointState

        c = self.client
        names = [c.getJointInfo(self.body, j)[1].decode() for j in (*ARM_JOINTS, *FINGER_JOINTS)]
        values = [s[0] for s in c.getJointStates(self.body, [*ARM_JOINTS, *FINGER_JOINTS])]
        return JointState(dict(zip(names, map(float, values))), np.eye(4))

    def ee_pose(self) -> np.ndarray:
        state = self.client.getLinkState(self.body, EE_LINK, computeForwardKinematics=True)
        return pose_from_pybullet(state[4], state[5])

    def hand_T_body(self, body: int) -> np.ndarray:
        """The pose of ``body`` in the hand frame (constant while a grasp holds)."""
        return np.linalg.inv(self.ee_pose()) @ pose_from_pybullet(*self.client.getBasePositionAndOrientation(body))

    # -- kinematics -----------------------------------------------------------------------------

    def forward(self, q: Sequence[float]) -> np.ndarray:
        """End-effector pose at ``q`` (restores the current joints)."""
        saved = self.joints()
        self._set(q)
        pose = self.ee_pose()
        self._set(saved)
        return pose

    def _set(self, q: Sequence[float]) -> None:
        for j, v in zip(ARM_JOINTS, q):
            self.client.resetJointState(self.body, j, float(v))

    def _solve_from(self, rest: np.ndarray, pos, quat, s: IKSettings) -> np.ndarray:
        self._set(rest)
        ranges = (self.upper - self.lower).tolist()
        q = rest
        for _ in range(3):  # a few outer refinements from the last solution
            sol = self.client.calculateInverseKinematics(
                self.body, EE_LINK, pos, quat, lowerLimits=self.lower.tolist(), upperLimits=self.upper.tolist(),
                jointRanges=ranges, restPoses=rest.tolist(), maxNumIterations=s.iterations, residualThreshold=1e-6,
            )
            q = np.clip(np.asarray(sol[:7]), self.lower, self.upper)
            self._set(q)
        return q

    def _reaches(self, pose: np.ndarray, s: IKSettings) -> tuple[bool, float]:
        reached = self.ee_pose()
        err_p = float(np.linalg.norm(reached[:3, 3] - pose[:3, 3]))
        err_r = rotation_angle(reached[:3, :3].T @ pose[:3, :3])
        return err_p <= s.position_tolerance and err_r <= s.angle_tolerance, err_p + 0.1 * err_r

    def inverse(
        self,
        pose: np.ndarray,
        settings: IKSettings | None = None,
        seed_q: Sequence[float] | None = None,
        is_free: StateCheck | None = None,
        near: Sequence[float] | None = None,
    ) -> np.ndarray:
        """Joints reaching ``pose`` (4x4) within the tolerances, inside the joint limits, checked
        by forward kinematics and, when ``is_free`` is given, collision-free. Every seed is tried
        (``seed_q``, the current joints, the rest pose, then seeded random configurations) and
        the valid solution nearest ``near`` (default: ``seed_q``, else the current joints) is
        returned.

        Raises:
            IKError: no seed gave a valid solution.
        """
        s = settings or self.settings.ik
        pos, quat = pose_to_pybullet(pose)
        rng = np.random.default_rng(s.seed)
        saved = self.joints()
        reference = np.asarray(near if near is not None else (seed_q if seed_q is not None else saved), dtype=np.float64)
        seeds = ([np.asarray(seed_q, dtype=np.float64)] if seed_q is not None else []) + [saved, np.asarray(REST_POSE)]
        seeds += [rng.uniform(self.lower, self.upper) for _ in range(max(0, s.restarts - len(seeds)))]
        solutions, best, collided = [], np.inf, 0
        try:
            for rest in seeds[: max(1, s.restarts)]:
                q = self._solve_from(rest, pos, quat, s)
                ok, err = self._reaches(pose, s)
                best = min(best, err)
                if not ok:
                    continue
                if is_free is not None and not is_free(q):
                    collided += 1
                    continue
                solutions.append(q)
        finally:
            self._set(saved)
        if not solutions:
            why = f"{collided} solutions in collision" if collided else f"best error {best:.3f}"
            raise IKError(f"inverse kinematics failed ({why}) for target at {np.round(pose[:3, 3], 3).tolist()}")
        return min(solutions, key=lambda q: float(np.linalg.norm(q - reference)))

    def cartesian_path(self, q_start: Sequence[float], goal: np.ndarray, is_free: StateCheck | None = None) -> list[np.ndarray]:
        """Joint waypoints that move the hand in a straight line (and a slerp of its rotation)
        from its pose at ``q_start`` to ``goal``: IK along interpolated poses, each seeded by the
        previous waypoint. ``is_free`` (optional) checks every waypoint.

        Raises:
            IKError: a waypoint has no solution near the previous one (a branch jump, a joint
                limit or a collision on the way).
        """
        s = self.settings
        q_prev = np.asarray(q_start, dtype=np.float64)
        path = [q_prev]
        single = IKSettings(s.ik.position_tolerance, s.ik.angle_tolerance, 1, s.ik.iterations, s.ik.seed)
        for pose in interpolate_poses(self.forward(q_prev), goal, s.cartesian_step, s.cartesian_angle_step)[1:]:
            try:
                q = self.inverse(pose, single, seed_q=q_prev, is_free=is_free)
            except IKError:
                q = self.inverse(pose, seed_q=q_prev, is_free=is_free, near=q_prev)
            if np.abs(q - q_prev).max() > s.max_joint_step:
                raise IKError(f"straight-line move needs a joint jump of {np.abs(q - q_prev).max():.2f} rad at {np.round(pose[:3, 3], 3).tolist()}")
            path.append(q)
            q_prev = q
        return path

    # -- collisions -----------------------------------------------------------------------------

    def collision_checker(self, obstacles: Sequence[int], held: int | None = None, touching: Sequence[int] = ()) -> StateCheck:
        """``is_free(q)``: inside the joint limits, the arm at ``q`` touches no body of
        ``obstacles`` (the hand may touch those of ``touching`` by up to ``TOUCH_TOLERANCE``),
        and its hand does not touch its lower links. A held body moves with the hand and is
        checked against the obstacles too."""
        c = self.client
        offset = None
        if held is not None:
            held_state = c.getBasePositionAndOrientation(held)
            offset = np.linalg.inv(self.ee_pose()) @ pose_from_pybullet(*held_state)
        saved = self.joints()
        bodies = list(obstacles) + [b for b in touching if b not in obstacles]

        def is_free(q: np.ndarray) -> bool:
            if np.any(q < self.lower - 1e-9) or np.any(q > self.upper + 1e-9):
                return False
            self._set(q)
            if offset is not None:
                pos, quat = pose_to_pybullet(self.ee_pose() @ offset)
                c.resetBasePositionAndOrientation(held, pos, quat)
            c.performCollisionDetection()
            try:
                for ob in bodies:
                    hand_may_touch = ob in touching
                    for pt in c.getClosestPoints(self.body, ob, 0.0):
                        # the base and first link stand on the table: links 2 and up are checked
                        if pt[3] < 2:
                            continue
                        if not (hand_may_touch and pt[3] in HAND_LINKS and pt[8] > -TOUCH_TOLERANCE):
                            return False
                    if held is not None and ob != held and c.getClosestPoints(held, ob, 0.0):
                        return False
                for a in SELF_CHECK_LOW:  # the hand against the lower arm
                    for b in HAND_LINKS:
                        if c.getClosestPoints(self.body, self.body, 0.0, linkIndexA=a, linkIndexB=b):
                            return False
                return True
            finally:
                self._set(saved)
                if held is not None:  # put the held body back where the hand has it
                    c.resetBasePositionAndOrientation(held, *held_state)

        return is_free

    # -- execution ------------------------------------------------------------------------------

    def _command(self, q: Sequence[float], fingers: float) -> None:
        import pybullet as pb

        c = self.client
        s = self.settings
        c.setJointMotorControlArray(self.body, list(ARM_JOINTS), pb.POSITION_CONTROL, targetPositions=list(q), forces=[s.arm_force] * 7, positionGains=[0.3] * 7)
        c.setJointMotorControlArray(self.body, list(FINGER_JOINTS), pb.POSITION_CONTROL, targetPositions=[fingers] * 2, forces=[s.contact.finger_force] * 2)

    def follow(self, path: Sequence[np.ndarray], fingers: float, settle_steps: int | None = None, holding: bool = False) -> None:
        """Drive the arm along ``path`` with position control (targets ``joint_step`` apart,
        each held ``steps_per_waypoint`` steps, or ``carry_steps_per_waypoint`` when
        ``holding`` the object), then let it settle."""
        s = self.settings
        steps = s.carry_steps_per_waypoint if holding else s.steps_per_waypoint
        for q in densify(list(path), s.joint_step):
            self._command(q, fingers)
            self.scene.step(steps)
        self.scene.step(self.settings.settle_steps if settle_steps is None else settle_steps)

    def set_fingers(self, opening: float, steps: int | None = None) -> None:
        """Open (0.04) or close (0.0) the fingers at the current arm target."""
        self._command(self.joints(), opening)
        self.scene.step(self.settings.close_steps if steps is None else steps)

    def plan(self, goal: Sequence[float], obstacles: Sequence[int], held: int | None = None) -> PlanResult:
        """A collision-free joint path from the current joints to ``goal`` (OMPL RRT-Connect)."""
        is_free = self.collision_checker(obstacles, held)
        return plan_path(self.joints(), goal, is_free, self.lower, self.upper, self.settings.planner)

    def finger_contacts(self, body: int) -> int:
        """How many of the two fingers touch ``body``."""
        return sum(bool(self.client.getContactPoints(self.body, body, linkIndexA=j)) for j in FINGER_JOINTS)


__all__ = ["ARM_JOINTS", "EE_LINK", "FINGER_OPEN", "IKError", "IKSettings", "Panda", "REST_POSE", "interpolate_poses"]
