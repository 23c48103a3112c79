"""Declared meshes (scans or models of a known category) as simulator instances.

An object is declared in a small YAML file (see ``scanned_objects.yaml``, which declares the real
scanned mug and cups of ``../shared/data/scanned_objects``)::

    objects:
      - name: mug               # the instance's name in episodes
        category: mug           # the task it runs on
        folder: mug             # relative to the base folder given at load time (default: the file's)
        visual: textured.obj    # optional (default textured.obj); collision: collision.obj
        up: +z                  # the file axis that points up: the category's +y
        front: +x               # the file axis along the category's +z
        scale: 1.0              # optional; mass: 0.1 (kg at scale 1, scales with the volume)
        keypoints: rule:mug     # optional: a rule name, or {id: [x, y, z]} in file coordinates

Keypoints only score episodes (methods see camera clouds); an object declared without them runs
episodes that cannot be scored against ground truth and is refused by the episode runner.

The ``mug`` rule annotates scanned mugs, which nobody labelled, geometrically (the mug frame: y
up, handle toward -z, as the procedural mugs):

- the body axis is the vertical line through the centre of the body's circle, found on the
  horizontal axis across the handle (mid-range) and along it (the far side from the handle plus
  the body radius);
- rim keypoints (0-3) sit on the top rim at the diagonals (half a wall inside the outer radius),
  bottom keypoints (4-7) on the base circle at the diagonals;
- handle keypoints: top (8) and bottom (10) are the highest and lowest handle points, middle (9)
  the handle point farthest from the axis.

These ground-truth keypoints score episodes only; methods see camera clouds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import numpy as np

from useek.data.synthetic.mug import DIAGONALS

#: the shipped declarations of the scanned mug and cups (folders relative to their root)
SCANNED_OBJECTS_FILE = Path(__file__).with_name("scanned_objects.yaml")
COLLISION_FILE = "collision.obj"
VISUAL_FILE = "textured.obj"
_AXES = {"x": 0, "y": 1, "z": 2}
#: a point is on the handle when its distance from the body axis exceeds the radius by this factor
HANDLE_MARGIN = 1.12


@dataclass
class ScannedObject:
    """One scanned object in the category frame.

    Attributes:
        canonical_from_file: rotation (3x3) taking the mesh files' coordinates to the category frame.
        vertices: (V, 3) visual mesh vertices in the category frame (metres).
        faces: (F, 3) visual mesh triangles.
        keypoints: semantic id -> position in the category frame.
        surface: (M, 3) surface samples in the category frame (scoring only).
    """

    name: str
    folder: Path
    canonical_from_file: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    keypoints: dict[int, np.ndarray]
    surface: np.ndarray
    mass: float = 0.1
    scale: float = 1.0
    category: str = "mug"
    visual: str = VISUAL_FILE
    collision: str = COLLISION_FILE

    @property
    def collision_file(self) -> Path:
        return self.folder / self.collision

    @property
    def visual_file(self) -> Path:
        return self.folder / self.visual


def parse_axis(text: str) -> np.ndarray:
    """``"+z"``, ``"-x"``, ... as a unit vector of the file's coordinates.

    Raises:
        ValueError: anything else.
    """
    t = str(text).strip().lower()
    if len(t) != 2 or t[0] not in "+-" or t[1] not in _AXES:
        raise ValueError(f"an axis is written +x, -x, +y, -y, +z or -z, got {text!r}")
    v = np.zeros(3)
    v[_AXES[t[1]]] = 1.0 if t[0] == "+" else -1.0
    return v


def axes_rotation(up: str, front: str) -> np.ndarray:
    """Rotation (rows: the file's coordinates of the category axes) from a mesh whose ``up`` axis
    is the category's +y and whose ``front`` axis is its +z.

    Raises:
        ValueError: a malformed axis, or up and front along the same line.
    """
    y, z = parse_axis(up), parse_axis(front)
    if abs(float(y @ z)) > 0.5:
        raise ValueError(f"up ({up}) and front ({front}) must be different axes")
    return np.stack([np.cross(y, z), y, z])


def mug_keypoints(points: np.ndarray) -> dict[int, np.ndarray]:
    """The rule of the module docstring on surface samples (N, 3) in the mug frame.

    Raises:
        ValueError: no handle found (no point far enough from the body axis).
    """
    P = np.asarray(points, dtype=np.float64)
    lo, hi = P.min(axis=0), P.max(axis=0)
    cx = 0.5 * (lo[0] + hi[0])  # across the handle: symmetric
    radius = 0.5 * (hi[0] - lo[0])
    cz = hi[2] - radius  # along the handle (at -z): the far side is the body's
    top, bottom = hi[1], lo[1]
    horizontal = np.hypot(P[:, 0] - cx, P[:, 2] - cz)
    handle = P[(horizontal > HANDLE_MARGIN * radius) & (P[:, 2] < cz)]
    if len(handle) < 3:
        raise ValueError("no handle found: no surface point is far enough from the body axis")
    near_top = P[P[:, 1] > top - 0.05 * (top - bottom)]
    wall = float(np.clip(radius - np.percentile(np.hypot(near_top[:, 0] - cx, near_top[:, 2] - cz), 10), 0.0, 0.3 * radius))
    kp: dict[int, np.ndarray] = {}
    for kid, a in DIAGONALS.items():
        r_rim = radius - wall / 2
        kp[kid] = np.array([cx + r_rim * np.cos(a), top, cz + r_rim * np.sin(a)])
        kp[kid + 4] = np.array([cx + radius * np.cos(a), bottom, cz + radius * np.sin(a)])
    h_dist = np.hypot(handle[:, 0] - cx, handle[:, 2] - cz)
    kp[8] = handle[np.argmax(handle[:, 1])]
    kp[9] = handle[np.argmax(h_dist)]
    kp[10] = handle[np.argmin(handle[:, 1])]
    return kp


#: keypoint rules a declaration may name (``keypoints: rule:<name>``): surface samples in the
#: category frame -> semantic id -> position
KEYPOINT_RULES: dict[str, Callable[[np.ndarray], dict[int, np.ndarray]]] = {"mug": mug_keypoints}


@dataclass(frozen=True)
class ObjectDeclaration:
    """One declared object (see the module docstring for the file format)."""

    name: str
    category: str
    folder: Path
    up: str
    front: str
    visual: str = VISUAL_FILE
    collision: str = COLLISION_FILE
    scale: float = 1.0
    mass: float = 0.1
    keypoint_rule: str | None = None
    keypoints: dict[int, tuple[float, float, float]] = field(default_factory=dict)

    @property
    def rotation(self) -> np.ndarray:
        return axes_rotation(self.up, self.front)


def _declaration(d: Any, base: Path, where: str) -> ObjectDeclaration:
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a mapping, got {d!r}")
    known = {"name", "category", "folder", "visual", "collision", "up", "front", "scale", "mass", "keypoints"}
    if set(d) - known:
        raise ValueError(f"{where}: unknown keys {sorted(set(d) - known)}; known: {', '.join(sorted(known))}")
    missing = [k for k in ("name", "category", "folder", "up", "front") if k not in d]
    if missing:
        raise ValueError(f"{where}: missing {missing}")
    for k in ("scale", "mass"):
        v = d.get(k, 1.0)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v) or v <= 0:
            raise ValueError(f"{where}.{k}: expected a positive number, got {v!r}")
    rule, points = None, {}
    kp = d.get("keypoints")
    if isinstance(kp, str):
        rule = kp.removeprefix("rule:")
        if not kp.startswith("rule:") or rule not in KEYPOINT_RULES:
            raise ValueError(f"{where}.keypoints: unknown rule {kp!r}; rules: {', '.join('rule:' + r for r in KEYPOINT_RULES)}")
    elif isinstance(kp, dict):
        for kid, xyz in kp.items():
            ok = isinstance(kid, int) and isinstance(xyz, list) and len(xyz) == 3 and all(isinstance(v, (int, float)) and np.isfinite(v) for v in xyz)
            if not ok:
                raise ValueError(f"{where}.keypoints: expected id: [x, y, z] (finite numbers), got {kid!r}: {xyz!r}")
            points[int(kid)] = tuple(float(v) for v in xyz)
    elif kp is not None:
        raise ValueError(f"{where}.keypoints: expected a rule name (rule:mug) or a mapping id -> [x, y, z], got {kp!r}")
    decl = ObjectDeclaration(
        str(d["name"]), str(d["category"]), base / str(d["folder"]), str(d["up"]), str(d["front"]),
        str(d.get("visual", VISUAL_FILE)), str(d.get("collision", COLLISION_FILE)), float(d.get("scale", 1.0)), float(d.get("mass", 0.1)), rule, points,
    )
    try:
        decl.rotation
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    return decl


def load_declarations(path: str | Path = SCANNED_OBJECTS_FILE, base: str | Path | None = None) -> dict[str, ObjectDeclaration]:
    """The objects declared in ``path``, by name; folders resolve against ``base`` (default: the
    file's folder).

    Raises:
        FileNotFoundError, ValueError: a missing file, a malformed declaration (named), or a
            name declared twice.
    """
    from useek.io import read_yaml_mapping

    data = read_yaml_mapping(path, "'objects' to a list of declarations")
    entries = data.get("objects")
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{path}: expected 'objects:' with a non-empty list of declarations")
    root = Path(base) if base is not None else Path(path).parent
    out: dict[str, ObjectDeclaration] = {}
    for i, d in enumerate(entries):
        decl = _declaration(d, root, f"{path}: objects[{i}]")
        if decl.name in out:
            raise ValueError(f"{path}: object {decl.name!r} is declared twice")
        out[decl.name] = decl
    return out


def load_declared(decl: ObjectDeclaration, scale: float = 1.0, surface_points: int = 3000) -> ScannedObject:
    """The declared object in its category frame, uniformly scaled by ``scale`` times its
    declared scale (the Panda's fingers open 8 cm; the scanned mug is 9.3 cm wide). Its mass
    scales with the volume.

    Raises:
        ValueError: the scale is not positive.
        FileNotFoundError: its mesh files are missing.
    """
    import trimesh

    for f in (decl.collision, decl.visual):
        if not (decl.folder / f).is_file():
            raise FileNotFoundError(f"declared object {decl.name!r}: file missing: {decl.folder / f}")
    if not scale > 0:
        raise ValueError(f"scale must be positive, got {scale}")
    s = float(scale) * decl.scale
    R = decl.rotation
    mesh = trimesh.load(decl.folder / decl.visual, force="mesh")
    vertices = s * np.asarray(mesh.vertices, dtype=np.float64) @ R.T
    samples = s * trimesh.sample.sample_surface(mesh, surface_points, seed=0)[0] @ R.T
    if decl.keypoint_rule is not None:
        keypoints = KEYPOINT_RULES[decl.keypoint_rule](samples)
    else:
        keypoints = {k: s * (R @ np.asarray(v)) for k, v in decl.keypoints.items()}
    return ScannedObject(
        decl.name, decl.folder, R, vertices, np.asarray(mesh.faces, dtype=np.int64), keypoints, np.asarray(samples), decl.mass * s**3, s,
        decl.category, decl.visual, decl.collision,
    )


@lru_cache(maxsize=8)
def _cached_declarations(path: str, base: str | None) -> dict[str, ObjectDeclaration]:
    return load_declarations(path, base)


def declared_objects(path: str | Path | None = None, base: str | Path | None = None, category: str | None = None) -> dict[str, ObjectDeclaration]:
    """The declarations of ``path`` (default: the shipped scanned mug and cups, folders under
    ``base``), only those of ``category`` when given."""
    decls = _cached_declarations(str(path or SCANNED_OBJECTS_FILE), None if base is None else str(base))
    return {n: d for n, d in decls.items() if category is None or d.category == category}


def load_scanned(root: str | Path, name: str, scale: float = 1.0, objects_file: str | Path | None = None) -> ScannedObject:
    """The declared object ``name`` of ``objects_file`` (default: the shipped scanned mug and
    cups), its folder under ``root``, scaled by ``scale``.

    Raises:
        ValueError: ``name`` is not declared there, or the scale is not positive.
        FileNotFoundError: its files are missing under ``root``.
    """
    decls = declared_objects(objects_file, root)
    if name not in decls:
        raise ValueError(f"unknown scanned object {name!r}; declared: {', '.join(decls)}")
    return load_declared(decls[name], scale)


__all__ = [
    "KEYPOINT_RULES", "SCANNED_OBJECTS_FILE", "ObjectDeclaration", "ScannedObject", "axes_rotation", "declared_objects", "load_declarations",
    "load_declared", "load_scanned", "mug_keypoints", "parse_axis",
]
