"""The Franka Panda of ``pybullet_data``: inverse kinematics checked by forward kinematics,
collision checks for the planner, position-controlled execution and the parallel gripper.

The end effector is the ``panda_grasptarget`` link: its z axis is the approach direction (out of
the palm, between the fingers) and the fingers close along its y axis.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from useek.geometry.transforms import rotation_angle
from useek.sim.planner import PlannerSettings, densify, rrt_connect
from useek.sim.scene import Scene, pose_from_pybullet, pose_to_pybullet

ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
EE_LINK = 11
HAND_LINKS = (8, 9, 10)
SELF_CHECK_LOW = (0, 1, 2, 3)
REST_POSE = (0.0, -0.5, 0.0, -2.2, 0.0, 1.8, 0.785)
FINGER_OPEN = 0.04


class IKError(RuntimeError):
    """No joint configuration reaches the pose within the tolerances and joint limits."""


@dataclass(frozen=True)
class IKSettings:
    """Inverse-kinematics tolerances and restarts."""

    position_tolerance: float = 0.005
    angle_tolerance: float = 0.03
    restarts: int = 8
    iterations: int = 200
    seed: int = 0


class Panda:
    """A Panda standing on the table at the world origin."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        c = scene.client
        self.body = c.loadURDF("franka_panda/panda.urdf", [0, 0, 0], useFixedBase=True)
        info = [c.getJointInfo(self.body, j) for j in ARM_JOINTS]
        self.lower = np.array([i[8] for i in info])
        self.upper = np.array([i[9] for i in info])
        for j in FINGER_JOINTS:
            c.changeDynamics(self.body, j, lateralFriction=1.5, spinningFriction=0.2)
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

    def ee_pose(self) -> np.ndarray:
        state = self.client.getLinkState(self.body, EE_LINK, computeForwardKinematics=True)
        return pose_from_pybullet(state[4], state[5])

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

    def inverse(self, pose: np.ndarray, settings: IKSettings | None = None, seed_q: Sequence[float] | None = None) -> np.ndarray:
        """Joints reaching ``pose`` (4x4) within the tolerances, inside the joint limits, checked by
        forward kinematics; restarts from random rest poses.

        Raises:
            IKError: no restart converged.
        """
        s = settings or IKSettings()
        pos, quat = pose_to_pybullet(pose)
        rng = np.random.default_rng(s.seed)
        saved = self.joints()
        ranges = (self.upper - self.lower).tolist()
        best = (np.inf, None)
        try:
            for attempt in range(s.restarts):
                rest = np.asarray(seed_q if (attempt == 0 and seed_q is not None) else (REST_POSE if attempt <= 1 else rng.uniform(self.lower, self.upper)))
                self._set(rest)
                for _ in range(3):  # a few outer refinements from the last solution
                    sol = self.client.calculateInverseKinematics(
                        self.body, EE_LINK, pos, quat, lowerLimits=self.lower.tolist(), upperLimits=self.upper.tolist(),
                        jointRanges=ranges, restPoses=rest.tolist(), maxNumIterations=s.iterations, residualThreshold=1e-6,
                    )
                    q = np.clip(np.asarray(sol[:7]), self.lower, self.upper)
                    self._set(q)
                reached = self.ee_pose()
                err_p = float(np.linalg.norm(reached[:3, 3] - pose[:3, 3]))
                err_r = rotation_angle(reached[:3, :3].T @ pose[:3, :3])
                if err_p <= s.position_tolerance and err_r <= s.angle_tolerance:
                    return q
                best = min(best, (err_p + err_r * 0.1, q), key=lambda t: t[0])
        finally:
            self._set(saved)
        raise IKError(f"inverse kinematics failed (best error {best[0]:.3f}) for target at {np.round(pose[:3, 3], 3).tolist()}")

    # -- collisions -----------------------------------------------------------------------------

    def collision_checker(self, obstacles: Sequence[int], held: int | None = None, margin: float = 0.0):
        """``is_free(q)``: inside the joint limits, the arm at ``q`` touches no body of
        ``obstacles`` and its hand does not touch its lower links (a held body moves with the
        hand and is checked against the obstacles too)."""
        c = self.client
        offset = None
        if held is not None:
            held_state = c.getBasePositionAndOrientation(held)
            offset = np.linalg.inv(self.ee_pose()) @ pose_from_pybullet(*held_state)
        saved = self.joints()

        def is_free(q: np.ndarray) -> bool:
            if np.any(q < self.lower - 1e-9) or np.any(q > self.upper + 1e-9):
                return False
            self._set(q)
            if offset is not None:
                pos, quat = pose_to_pybullet(self.ee_pose() @ offset)
                c.resetBasePositionAndOrientation(held, pos, quat)
            c.performCollisionDetection()
            try:
                for ob in obstacles:
                    # the base and first link stand on the table: links 2 and up are checked
                    if any(pt[3] >= 2 for pt in c.getClosestPoints(self.body, ob, margin)):
                        return False
                    if held is not None and ob != held and c.getClosestPoints(held, ob, margin):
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

    def _command(self, q: Sequence[float], fingers: float, force: float = 240.0, finger_force: float = 60.0) -> None:
        import pybullet as pb

        c = self.client
        c.setJointMotorControlArray(self.body, list(ARM_JOINTS), pb.POSITION_CONTROL, targetPositions=list(q), forces=[force] * 7, positionGains=[0.3] * 7)
        c.setJointMotorControlArray(self.body, list(FINGER_JOINTS), pb.POSITION_CONTROL, targetPositions=[fingers] * 2, forces=[finger_force] * 2)

    def follow(self, path: Sequence[np.ndarray], fingers: float, resolution: float = 0.02, settle_steps: int = 60, steps_per_waypoint: int = 3) -> None:
        """Drive the arm along ``path`` with position control, then let it settle."""
        for q in densify(list(path), resolution):
            self._command(q, fingers)
            self.scene.step(steps_per_waypoint)
        self.scene.step(settle_steps)

    def set_fingers(self, opening: float, steps: int = 120) -> None:
        """Open (0.04) or close (0.0) the fingers at the current arm target."""
        self._command(self.joints(), opening)
        self.scene.step(steps)

    def plan(self, goal: Sequence[float], obstacles: Sequence[int], held: int | None = None, settings: PlannerSettings | None = None) -> list[np.ndarray]:
        """A collision-free joint path from the current joints to ``goal``."""
        is_free = self.collision_checker(obstacles, held)
        return rrt_connect(self.joints(), goal, is_free, self.lower, self.upper, settings)

    def finger_contacts(self, body: int) -> int:
        """How many of the two fingers touch ``body``."""
        return sum(bool(self.client.getContactPoints(self.body, body, linkIndexA=j)) for j in FINGER_JOINTS)


__all__ = ["ARM_JOINTS", "EE_LINK", "FINGER_OPEN", "IKError", "IKSettings", "Panda", "REST_POSE"]
