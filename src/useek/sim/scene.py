"""The PyBullet scene: a headless, seeded world with a table, procedural objects built as compound
bodies of their convex parts, and supports that hold an object in any SE(3) pose.

Units are metres. The table top is the plane z = 0 of the world; the robot stands on it at the
origin (see :mod:`useek.sim.panda`). Supports are rigid holders (the paper used wedges and
holders): before every simulation step a held object is put back where it was put, at rest, so
contacts (a finger brushing past) push the robot, never the object; the support is released once
the gripper holds it. (A PyBullet fixed constraint to the world, used before, let finger contacts
turn a held mug by 0.27 rad during the approach, whatever its force limit or ERP.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from useek.geometry.transforms import make_transform
from useek.sim.settings import ContactSettings

TIME_STEP = 1.0 / 240.0
MAX_COMPOUND_PARTS = 16
GRAVITY = -9.81
TABLE_HALF_EXTENTS = (0.8, 0.8, 0.02)


def direct_client():
    """A headless PyBullet client (DIRECT mode). PyBullet's C code prints a line
    (``argv[0]=``) on every connection; it is kept off the process's stdout."""
    import os
    import sys

    import pybullet as pb
    from pybullet_utils.bullet_client import BulletClient

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            return BulletClient(connection_mode=pb.DIRECT)
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def pose_to_pybullet(pose: np.ndarray) -> tuple[list[float], list[float]]:
    """``(position, quaternion xyzw)`` of a 4x4 pose."""
    from scipy.spatial.transform import Rotation

    pose = np.asarray(pose, dtype=np.float64)
    return pose[:3, 3].tolist(), Rotation.from_matrix(pose[:3, :3]).as_quat().tolist()


def pose_from_pybullet(position, quaternion) -> np.ndarray:
    """The 4x4 pose of a PyBullet ``(position, quaternion xyzw)``."""
    from scipy.spatial.transform import Rotation

    return make_transform(Rotation.from_quat(np.asarray(quaternion, dtype=np.float64)).as_matrix(), np.asarray(position, dtype=np.float64))


@dataclass
class SimObject:
    """A body in the scene and what the episode needs to know about it.

    Attributes:
        body: PyBullet body id.
        keypoints: semantic id -> position in the body frame (the canonical metric frame).
        support: the pose ``(position, quaternion)`` a support holds it at, or None.
    """

    body: int
    keypoints: dict[int, np.ndarray]
    category: str
    model_id: str
    mass: float
    surface: np.ndarray | None = None  # (M, 3) surface samples in the body frame (ground truth)
    support: tuple | None = None
    symmetry: str | None = None  # a category axis about which a turn leaves the object the same (scoring)

    def pose(self, client) -> np.ndarray:
        return pose_from_pybullet(*client.getBasePositionAndOrientation(self.body))

    def world_keypoints(self, client) -> dict[int, np.ndarray]:
        T = self.pose(client)
        return {k: T[:3, :3] @ v + T[:3, 3] for k, v in self.keypoints.items()}

    def world_surface(self, client) -> np.ndarray:
        """The ground-truth surface samples in the world frame (for scoring, never for methods)."""
        if self.surface is None:
            raise ValueError(f"body {self.body} has no surface samples")
        T = self.pose(client)
        return self.surface @ T[:3, :3].T + T[:3, 3]


@dataclass
class Scene:
    """A PyBullet world in DIRECT mode with a table (``client`` is a private BulletClient)."""

    seed: int = 0
    contact: ContactSettings = field(default_factory=ContactSettings)
    client: object = field(init=False)
    table: int = field(init=False)
    #: callables ``hook(steps_so_far)`` run after every simulation step (episode recording)
    step_hooks: list = field(init=False, default_factory=list)
    steps: int = field(init=False, default=0)
    #: body id -> held object, put back at its support pose before every step
    held: dict = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        import pybullet as pb
        import pybullet_data

        self.client = direct_client()
        c = self.client
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        c.setTimeStep(TIME_STEP)
        c.setGravity(0, 0, GRAVITY)
        c.setPhysicsEngineParameter(deterministicOverlappingPairs=1, numSolverIterations=100)
        shape = c.createCollisionShape(pb.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS)
        visual = c.createVisualShape(pb.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS, rgbaColor=[0.6, 0.5, 0.4, 1])
        self.table = c.createMultiBody(0, shape, visual, basePosition=[0.3, 0, -TABLE_HALF_EXTENTS[2]])
        c.changeDynamics(self.table, -1, lateralFriction=0.8)

    def close(self) -> None:
        try:
            self.client.disconnect()
        except Exception:  # noqa: BLE001 - already gone
            pass

    def __enter__(self) -> Scene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def step(self, count: int = 1) -> None:
        for _ in range(count):
            for obj in self.held.values():
                self.client.resetBasePositionAndOrientation(obj.body, *obj.support)
                self.client.resetBaseVelocity(obj.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
            self.client.stepSimulation()
            self.steps += 1
            for hook in self.step_hooks:
                hook(self.steps)

    def add_procedural_object(self, root: Path, category: str, model_id: str, pose: np.ndarray, density: float = 150.0) -> SimObject:
        """Build a generated shape (``useek generate`` meshes) as one rigid body whose collision
        shape is the compound of its convex parts, at ``pose`` (4x4, world_T_object), held
        there by a support. Mass = union volume x ``density`` (150 kg/m^3: a hollow plastic toy);
        friction is high, with torsional (spinning) friction, like rubber finger pads: without
        it, point contacts let a held object pivot about the finger axis."""
        import pybullet as pb

        from useek.data.categories import get_category
        from useek.data.synthetic.dataset import mesh_dir

        class_id = get_category(category).class_id
        parts, meta = _procedural_parts(str(root), class_id, model_id)
        folder = mesh_dir(root, class_id, model_id)
        visual = self.client.createVisualShape(pb.GEOM_MESH, fileName=str(folder / "mesh.obj"), rgbaColor=[0.3, 0.5, 0.8, 1])
        mass = max(0.02, density * float(sum(abs(p.volume) for p in parts)))
        body, n = self._compound_body([str(folder / rel) for rel in meta["parts"]], visual, mass, pose)
        keypoints = {int(k): np.asarray(v, dtype=np.float64) for k, v in meta["keypoints"].items()}
        import trimesh

        surface = trimesh.sample.sample_surface(trimesh.util.concatenate(parts), 3000, seed=0)[0]
        return self._held_object(SimObject(body, keypoints, category, model_id, mass, np.asarray(surface, dtype=np.float64)), n)

    def _compound_body(self, files: list[str], visual: int, mass: float, pose: np.ndarray, scale: float = 1.0, orientation=(0.0, 0.0, 0.0, 1.0)) -> tuple[int, int]:
        """One rigid body whose collision shape is the compound of the convex hulls of
        ``files`` (scaled by ``scale`` and turned by the quaternion ``orientation``), at
        ``pose``; ``(body id, number of extra links)``. PyBullet keeps at most 16 children per
        compound shape: longer lists become a base and rigidly fixed links of up to 16 parts."""
        import pybullet as pb

        c = self.client
        chunks = [files[i : i + MAX_COMPOUND_PARTS] for i in range(0, len(files), MAX_COMPOUND_PARTS)]
        shapes = [
            c.createCollisionShapeArray([pb.GEOM_MESH] * len(ch), fileNames=ch, meshScales=[[scale] * 3] * len(ch), collisionFrameOrientations=[list(orientation)] * len(ch))
            for ch in chunks
        ]
        share = mass / len(chunks)
        pos, quat = pose_to_pybullet(pose)
        n = len(chunks) - 1
        body = c.createMultiBody(
            share, shapes[0], visual, basePosition=pos, baseOrientation=quat, linkMasses=[share] * n, linkCollisionShapeIndices=shapes[1:],
            linkVisualShapeIndices=[-1] * n, linkPositions=[[0, 0, 0]] * n, linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[[0, 0, 0]] * n, linkInertialFrameOrientations=[[0, 0, 0, 1]] * n, linkParentIndices=[0] * n,
            linkJointTypes=[pb.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n,
        )
        return body, n

    def add_scanned_object(self, scanned, pose: np.ndarray) -> SimObject:
        """Build a scanned mesh (:class:`useek.sim.scanned.ScannedObject`) as one rigid body at
        ``pose`` (world_T_object, the object in its category frame), held by a support. The
        collision file's parts (a convex decomposition) become the children of a compound."""
        import pybullet as pb

        from useek.geometry.transforms import make_transform

        c = self.client
        _, quat = pose_to_pybullet(make_transform(np.asarray(scanned.canonical_from_file)))
        # the visual mesh from its arrays (already in the category frame): the scans' material
        # files name texture images that are not shipped, and PyBullet warns about each
        visual = c.createVisualShape(
            pb.GEOM_MESH, vertices=np.asarray(scanned.vertices).tolist(), indices=np.asarray(scanned.faces).reshape(-1).tolist(), rgbaColor=[0.85, 0.85, 0.8, 1]
        )
        files = [str(f) for f in scanned.collision_files]
        body, n = self._compound_body(files, visual, scanned.mass, pose, float(scanned.scale), quat)
        obj = SimObject(body, dict(scanned.keypoints), scanned.category, scanned.name, scanned.mass, np.asarray(scanned.surface), symmetry=scanned.symmetry)
        return self._held_object(obj, n)

    def _held_object(self, obj: SimObject, links: int) -> SimObject:
        """Give ``obj``'s base and ``links`` links the shared contact model, and hold it."""
        k = self.contact
        for link in range(-1, links):
            self.client.changeDynamics(
                obj.body, link, lateralFriction=k.object_lateral_friction, spinningFriction=k.object_spinning_friction,
                rollingFriction=k.object_rolling_friction, frictionAnchor=int(k.friction_anchor),
            )
        self.hold(obj)
        return obj

    def hold(self, obj: SimObject) -> None:
        """Hold ``obj`` rigidly where it is now (a support)."""
        if obj.support is not None:
            return
        obj.support = self.client.getBasePositionAndOrientation(obj.body)
        self.held[obj.body] = obj

    def release(self, obj: SimObject) -> None:
        """Remove the support of ``obj`` (it falls or is carried from the next step on)."""
        if obj.support is not None:
            self.held.pop(obj.body, None)
            obj.support = None


@lru_cache(maxsize=32)
def _procedural_parts(root: str, class_id: str, model_id: str):
    """The parts and meta of a generated shape, read once per process: an episode needs them
    for the lift and again for the body (callers must not modify them)."""
    from useek.data.synthetic.dataset import load_procedural_parts

    parts, meta = load_procedural_parts(root, class_id, model_id)
    return tuple(parts), meta


def procedural_vertices(root: Path, category: str, model_id: str) -> np.ndarray:
    """The vertices of a generated shape's parts, in its body frame."""
    from useek.data.categories import get_category

    parts, _ = _procedural_parts(str(root), get_category(category).class_id, model_id)
    return np.concatenate([p.vertices for p in parts])


def lowest_point_lift(root: Path, category: str, model_id: str, rotation: np.ndarray, clearance: float = 0.03) -> float:
    """The height at which an object with ``rotation`` has its lowest mesh point ``clearance``
    above the table."""
    return lift_for(procedural_vertices(root, category, model_id), rotation, clearance)


def lift_for(vertices: np.ndarray, rotation: np.ndarray, clearance: float = 0.03) -> float:
    """The height at which ``vertices`` (object frame) rotated by ``rotation`` have their lowest
    point ``clearance`` above the table."""
    return float(clearance - (np.asarray(vertices) @ np.asarray(rotation).T)[:, 2].min())


__all__ = ["Scene", "SimObject", "TIME_STEP", "lowest_point_lift", "procedural_vertices", "pose_from_pybullet", "pose_to_pybullet"]
