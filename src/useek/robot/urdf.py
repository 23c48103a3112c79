"""A robot described by a URDF file: its kinematic tree, forward kinematics from a joint state, and
the convex hulls of its collision shapes. Pure numpy (plus trimesh to read mesh files): no
simulator is needed, so the same model serves recorded frames on a real robot and the simulator.

Supported: ``revolute``, ``continuous``, ``prismatic`` and ``fixed`` joints (``mimic`` joints
follow their leader), and collision geometry given as ``mesh`` (any format trimesh reads, with
``scale``), ``box``, ``cylinder`` or ``sphere``. Mesh paths may be ``package://PKG/...``,
``package://...``, ``file://...`` or relative to the URDF's folder.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from useek.geometry.transforms import make_transform

JOINT_KINDS = ("revolute", "continuous", "prismatic", "fixed")


class URDFError(ValueError):
    """A URDF that cannot be read as a robot (the message names the file and the element)."""


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The URDF rotation of fixed-axis roll, pitch, yaw: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


@dataclass(frozen=True)
class Joint:
    """One URDF joint: ``parent_T_child(q) = origin @ motion(q)``."""

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray  # 4x4
    axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    lower: float = -np.inf
    upper: float = np.inf
    mimic: tuple[str, float, float] | None = None  # (leader, multiplier, offset)

    def motion(self, q: float) -> np.ndarray:
        """The joint's own motion at position ``q`` (radians or metres)."""
        if self.kind in ("revolute", "continuous"):
            return make_transform(axis_rotation(self.axis, q))
        if self.kind == "prismatic":
            return make_transform(None, self.axis * q)
        return np.eye(4)


@dataclass(frozen=True)
class ConvexPart:
    """One convex collision part of a link, as the half-spaces of its hull in the link frame:
    ``normals @ p + offsets <= 0`` inside; ``centre`` and ``radius`` bound it."""

    link: str
    normals: np.ndarray  # (F, 3) unit outward normals
    offsets: np.ndarray  # (F,)
    centre: np.ndarray  # (3,)
    radius: float


@dataclass(frozen=True)
class RobotModel:
    """A robot's kinematic tree and the convex hulls of its collision shapes.

    Attributes:
        name: the URDF's robot name.
        root: the link no joint moves (the base).
        joints: every joint, parents before children.
        parts: the convex collision parts of the links.
    """

    name: str
    root: str
    joints: tuple[Joint, ...]
    parts: tuple[ConvexPart, ...]

    @property
    def movable_joints(self) -> tuple[str, ...]:
        """Names of the joints a joint state sets (neither fixed nor mimicking another)."""
        return tuple(j.name for j in self.joints if j.kind != "fixed" and j.mimic is None)

    @property
    def links(self) -> tuple[str, ...]:
        return (self.root, *(j.child for j in self.joints))

    def link_poses(self, joint_state: Mapping[str, float], base: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """``world_T_link`` of every link at ``joint_state`` (joint name -> position), the root
        at ``base`` (default: the world origin). A mimic joint absent from the state follows its
        leader; one present takes its measured value.

        Raises:
            ValueError: a movable joint missing from the state, a joint the robot lacks, or a
                non-finite value.
        """
        state = check_joint_state(self, joint_state)
        poses = {self.root: np.eye(4) if base is None else np.asarray(base, dtype=np.float64)}
        for j in self.joints:
            q = 0.0
            if j.kind != "fixed":  # a mimic joint follows its leader unless the state measures it
                q = state[j.name] if j.mimic is None or j.name in state else j.mimic[1] * state[j.mimic[0]] + j.mimic[2]
            poses[j.child] = poses[j.parent] @ j.origin @ j.motion(q)
        return poses

    def link_pose(self, link: str, joint_state: Mapping[str, float], base: np.ndarray | None = None) -> np.ndarray:
        """``world_T_link`` of one link.

        Raises:
            ValueError: an unknown link (the message lists the robot's links), or a bad state.
        """
        if link not in self.links:
            raise ValueError(f"robot {self.name!r} has no link {link!r}; links: {', '.join(self.links)}")
        return self.link_poses(joint_state, base)[link]


def check_joint_state(model: RobotModel, joint_state: Mapping[str, float]) -> dict[str, float]:
    """The state as ``{name: float}``, every movable joint present and finite.

    Raises:
        ValueError: a missing or unknown joint, or a value that is not a finite number.
    """
    if not isinstance(joint_state, Mapping):
        raise ValueError(f"a joint state is a mapping joint name -> position, got {type(joint_state).__name__}")
    names = {j.name for j in model.joints}
    unknown = sorted(set(joint_state) - names)
    if unknown:
        raise ValueError(f"joint state names joints that robot {model.name!r} lacks: {unknown}")
    missing = [n for n in model.movable_joints if n not in joint_state]
    if missing:
        raise ValueError(f"joint state lacks joints {missing} of robot {model.name!r}")
    out = {}
    for n, v in joint_state.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not np.isfinite(v):
            raise ValueError(f"joint {n!r}: expected a finite number, got {v!r}")
        out[str(n)] = float(v)
    return out


def _vector(text: str | None, default: Sequence[float], where: str) -> np.ndarray:
    if text is None:
        return np.asarray(default, dtype=np.float64)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise URDFError(f"{where}: expected numbers, got {text!r}") from None
    if values.shape != (len(default),) or not np.isfinite(values).all():
        raise URDFError(f"{where}: expected {len(default)} finite numbers, got {text!r}")
    return values


def _origin(element: ET.Element | None, where: str) -> np.ndarray:
    if element is None:
        return np.eye(4)
    xyz = _vector(element.get("xyz"), (0.0, 0.0, 0.0), f"{where} origin xyz")
    rpy = _vector(element.get("rpy"), (0.0, 0.0, 0.0), f"{where} origin rpy")
    return make_transform(rpy_matrix(*rpy), xyz)


def resolve_mesh(filename: str, urdf_dir: Path) -> Path:
    """The file a URDF mesh reference names (see the module docstring).

    Raises:
        URDFError: no such file.
    """
    rest = filename
    for prefix in ("package://", "file://"):
        if rest.startswith(prefix):
            rest = rest[len(prefix) :]
    candidates = [Path(rest)] if Path(rest).is_absolute() else [urdf_dir / rest]
    if filename.startswith("package://") and "/" in rest:
        candidates.append(urdf_dir / rest.split("/", 1)[1])  # package://PKG/path: PKG is the URDF's package
    for c in candidates:
        if c.is_file():
            return c
    raise URDFError(f"mesh {filename!r} not found (looked for {', '.join(str(c) for c in candidates)})")


def _geometry_points(geometry: ET.Element, urdf_dir: Path, where: str) -> np.ndarray | None:
    """Points whose convex hull is the geometry (in the geometry's own frame)."""
    import trimesh

    shape = next(iter(geometry), None)
    if shape is None:
        raise URDFError(f"{where}: empty geometry")
    if shape.tag == "mesh":
        if shape.get("filename") is None:
            raise URDFError(f"{where}: a mesh needs a filename")
        mesh = trimesh.load(resolve_mesh(shape.get("filename"), urdf_dir), force="mesh")
        return np.asarray(mesh.vertices, dtype=np.float64) * _vector(shape.get("scale"), (1.0, 1.0, 1.0), f"{where} mesh scale")
    if shape.tag == "box":
        half = _vector(shape.get("size"), (0.0, 0.0, 0.0), f"{where} box size") / 2
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    if shape.tag == "cylinder":
        r, h = float(shape.get("radius", "nan")), float(shape.get("length", "nan"))
        if not (r > 0 and h > 0):
            raise URDFError(f"{where}: a cylinder needs a positive radius and length")
        a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        ring = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
        return np.concatenate([np.column_stack([ring, np.full(24, z)]) for z in (-h / 2, h / 2)])
    if shape.tag == "sphere":
        r = float(shape.get("radius", "nan"))
        if not r > 0:
            raise URDFError(f"{where}: a sphere needs a positive radius")
        return np.asarray(trimesh.creation.icosphere(2, r).vertices)
    raise URDFError(f"{where}: unsupported geometry <{shape.tag}>")


def convex_part(link: str, points: np.ndarray) -> ConvexPart:
    """The convex hull of ``points`` (link frame) as a :class:`ConvexPart`.

    Raises:
        URDFError: the points span no volume.
    """
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError) as exc:
        raise URDFError(f"link {link!r}: a collision shape spans no volume ({exc})") from None
    centre = points[hull.vertices].mean(axis=0)
    radius = float(np.linalg.norm(points[hull.vertices] - centre, axis=1).max())
    return ConvexPart(link, hull.equations[:, :3].copy(), hull.equations[:, 3].copy(), centre, radius)


def load_urdf(path: str | Path) -> RobotModel:
    """The robot of a URDF file.

    Raises:
        FileNotFoundError: no such file.
        URDFError: malformed XML, an unsupported joint, a tree that is not one tree, or a
            collision mesh that cannot be found.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"URDF file not found: {path}")
    return _load_urdf(str(path.resolve()))


@lru_cache(maxsize=4)
def _load_urdf(path_text: str) -> RobotModel:
    path = Path(path_text)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise URDFError(f"{path}: not valid XML ({exc})") from None
    if root.tag != "robot":
        raise URDFError(f"{path}: the root element is <{root.tag}>, not <robot>")
    links = {el.get("name"): el for el in root.findall("link")}
    joints = []
    for el in root.findall("joint"):
        name, kind = el.get("name"), el.get("type")
        where = f"{path}: joint {name!r}"
        if kind not in JOINT_KINDS:
            raise URDFError(f"{where}: unsupported type {kind!r} (supported: {', '.join(JOINT_KINDS)})")
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None or parent.get("link") not in links or child.get("link") not in links:
            raise URDFError(f"{where}: parent and child must name links of the file")
        axis = _vector(el.find("axis").get("xyz") if el.find("axis") is not None else None, (1.0, 0.0, 0.0), f"{where} axis")
        if kind != "fixed":
            if np.linalg.norm(axis) < 1e-9:
                raise URDFError(f"{where}: the axis is the zero vector")
            axis = axis / np.linalg.norm(axis)
        limit = el.find("limit")
        lower = float(limit.get("lower", "-inf")) if limit is not None and kind != "continuous" else -np.inf
        upper = float(limit.get("upper", "inf")) if limit is not None and kind != "continuous" else np.inf
        mimic_el = el.find("mimic")
        mimic = None
        if mimic_el is not None:
            mimic = (str(mimic_el.get("joint")), float(mimic_el.get("multiplier", "1")), float(mimic_el.get("offset", "0")))
        joints.append(Joint(str(name), kind, parent.get("link"), child.get("link"), _origin(el.find("origin"), where), axis, lower, upper, mimic))
    children = [j.child for j in joints]
    roots = [n for n in links if n not in children]
    if len(roots) != 1 or len(set(children)) != len(children):
        raise URDFError(f"{path}: the links do not form one tree (roots: {roots})")
    names = {j.name for j in joints}
    for j in joints:
        if j.mimic is not None and j.mimic[0] not in names:
            raise URDFError(f"{path}: joint {j.name!r} mimics unknown joint {j.mimic[0]!r}")
    ordered = _tree_order(roots[0], joints)
    parts = []
    for name, el in links.items():
        for i, collision in enumerate(el.findall("collision")):
            geometry = collision.find("geometry")
            if geometry is None:
                continue
            where = f"{path}: link {name!r} collision {i}"
            local = _geometry_points(geometry, path.parent, where)
            T = _origin(collision.find("origin"), where)
            parts.append(convex_part(str(name), local @ T[:3, :3].T + T[:3, 3]))
    return RobotModel(str(root.get("name", path.stem)), roots[0], tuple(ordered), tuple(parts))


def _tree_order(root: str, joints: list[Joint]) -> list[Joint]:
    by_parent: dict[str, list[Joint]] = {}
    for j in joints:
        by_parent.setdefault(j.parent, []).append(j)
    out, frontier = [], [root]
    while frontier:
        link = frontier.pop(0)
        for j in by_parent.get(link, []):
            out.append(j)
            frontier.append(j.child)
    return out


__all__ = ["ConvexPart", "JOINT_KINDS", "Joint", "RobotModel", "URDFError", "axis_rotation", "check_joint_state", "convex_part", "load_urdf", "resolve_mesh", "rpy_matrix"]
