"""Declared meshes (scans or models of a known category) as simulator instances.

An object is declared in a small YAML file (``scanned_objects.yaml`` declares the scanned mug
and cups of ``../shared/data/scanned_objects``; ``real_objects.yaml`` the real mugs, cups, knives
and airplanes of ``../shared/data/real_objects``)::

    objects:
      - name: mug               # the instance's name in episodes
        category: mug           # the task it runs on
        folder: mug             # relative to the base folder given at load time (default: the file's)
        visual: textured.obj    # optional (default textured.obj)
        collision: collision.obj  # optional: one file, a list of convex parts, or vhacd
        up: +z                  # the file axis that points up: the category's +y
        front: +x               # the file axis along the category's +z
        scale: 1.0              # optional: file units to metres; mass: 0.1 (kg at scale 1, scales with the volume)
        keypoints: rule:mug     # optional: a rule, {id: [x, y, z]} in file coordinates, or
                                #   {keypointnet: ANNOTATIONS.json, model_id: ID} (xyz in the file's frame)
        symmetry: y             # optional: a turn about this category axis leaves the object the same

Collision: PyBullet makes the convex hull of a mesh file, so a concave object needs convex parts:
a list of part files (each a convex hull), or ``vhacd``: PyBullet's V-HACD decomposition of the
visual mesh, made once and cached outside the data folder (``$USEEK_CACHE``, default
``~/.cache/useek``).

Keypoints only score episodes (methods see camera clouds); an object declared without them runs
episodes that cannot be scored against ground truth and is refused by the episode runner. The
rules (:mod:`useek.sim.keypoint_rules`) annotate, geometrically, objects nobody labelled.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from useek.sim.keypoint_rules import KEYPOINT_RULES, mug_keypoints

#: the shipped declarations of the scanned mug and cups (folders relative to their root)
SCANNED_OBJECTS_FILE = Path(__file__).with_name("scanned_objects.yaml")
#: the shipped declarations of ../shared/data/real_objects (folders relative to that root)
REAL_OBJECTS_FILE = Path(__file__).with_name("real_objects.yaml")
#: names that stand for the shipped declaration files (``--objects real``)
SHIPPED_DECLARATIONS = {"scanned": SCANNED_OBJECTS_FILE, "real": REAL_OBJECTS_FILE}
COLLISION_FILE = "collision.obj"
VISUAL_FILE = "textured.obj"
#: ``collision: vhacd``: decompose the visual mesh into convex parts (PyBullet's V-HACD), once
VHACD = "vhacd"
SYMMETRY_AXES = ("x", "y", "z")
_AXES = {"x": 0, "y": 1, "z": 2}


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
    collision: str | tuple[str, ...] = COLLISION_FILE
    symmetry: str | None = None

    @property
    def collision_file(self) -> Path:
        """The one collision file (a declaration with several parts: the first)."""
        return self.collision_files[0]

    @property
    def collision_files(self) -> list[Path]:
        """The collision parts: the declared files, or the cached V-HACD decomposition."""
        if self.collision == VHACD:
            return [vhacd_parts(self.folder / self.visual)]
        names = (self.collision,) if isinstance(self.collision, str) else self.collision
        return [self.folder / n for n in names]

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


def cache_folder() -> Path:
    """Where derived files (V-HACD decompositions) are kept: ``$USEEK_CACHE`` or ``~/.cache/useek``."""
    import os

    return Path(os.environ.get("USEEK_CACHE") or Path.home() / ".cache" / "useek")


def vhacd_parts(mesh: Path) -> Path:
    """The V-HACD decomposition of ``mesh`` (one OBJ whose objects are convex parts), made once
    and cached under :func:`cache_folder` by the mesh's content hash. The mesh is first written
    again as a plain triangle OBJ (PyBullet's V-HACD crashed on a source OBJ as it is), and
    V-HACD runs in a child process, so that a crash there is an error here, not the end of the run.

    Raises:
        RuntimeError: V-HACD failed (the message names the mesh and its log).
    """
    import hashlib
    import subprocess
    import sys

    import trimesh

    digest = hashlib.sha256(Path(mesh).read_bytes()).hexdigest()[:16]
    folder = cache_folder() / "vhacd"
    out = folder / f"{Path(mesh).stem}_{digest}.obj"
    if out.is_file():
        return out
    folder.mkdir(parents=True, exist_ok=True)
    clean, log, tmp = (folder / f"{out.stem}.{kind}" for kind in ("source.obj", "log", "tmp.obj"))
    trimesh.load(mesh, force="mesh").export(clean)
    script = "import sys, pybullet as p; p.connect(p.DIRECT); p.vhacd(sys.argv[1], sys.argv[2], sys.argv[3], resolution=100000)"
    done = subprocess.run([sys.executable, "-c", script, str(clean), str(tmp), str(log)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    if done.returncode != 0 or not tmp.is_file():
        raise RuntimeError(f"V-HACD failed on {mesh} (exit {done.returncode}; log {log})")
    tmp.replace(out)
    return out


def keypointnet_keypoints(annotations: Path, model_id: str) -> dict[int, tuple[float, float, float]]:
    """The KeypointNet annotation of ``model_id`` in the annotations file (semantic id -> xyz in
    the model's file frame).

    Raises:
        ValueError: the file cannot be read, or does not annotate ``model_id``.
    """
    import json

    try:
        entries = json.loads(Path(annotations).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{annotations}: not a readable KeypointNet annotations file ({exc})") from None
    for entry in entries if isinstance(entries, list) else []:
        if isinstance(entry, dict) and entry.get("model_id") == model_id:
            return {int(k["semantic_id"]): tuple(float(v) for v in k["xyz"]) for k in entry.get("keypoints", [])}
    raise ValueError(f"{annotations} does not annotate model {model_id!r}")


@dataclass(frozen=True)
class ObjectDeclaration:
    """One declared object (see the module docstring for the file format)."""

    name: str
    category: str
    folder: Path
    up: str
    front: str
    visual: str = VISUAL_FILE
    collision: str | tuple[str, ...] = COLLISION_FILE
    scale: float = 1.0
    mass: float = 0.1
    keypoint_rule: str | None = None
    keypoints: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    symmetry: str | None = None
    keypointnet: tuple[Path, str] | None = None  # (annotations file, model id), read when the object is loaded

    @property
    def rotation(self) -> np.ndarray:
        return axes_rotation(self.up, self.front)


def _declaration(d: Any, base: Path, where: str) -> ObjectDeclaration:
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a mapping, got {d!r}")
    known = {"name", "category", "folder", "visual", "collision", "up", "front", "scale", "mass", "keypoints", "symmetry"}
    if set(d) - known:
        raise ValueError(f"{where}: unknown keys {sorted(set(d) - known)}; known: {', '.join(sorted(known))}")
    missing = [k for k in ("name", "category", "folder", "up", "front") if k not in d]
    if missing:
        raise ValueError(f"{where}: missing {missing}")
    for k in ("scale", "mass"):
        v = d.get(k, 1.0)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v) or v <= 0:
            raise ValueError(f"{where}.{k}: expected a positive number, got {v!r}")
    rule, points, keypointnet = None, {}, None
    kp = d.get("keypoints")
    if isinstance(kp, str):
        rule = kp.removeprefix("rule:")
        if not kp.startswith("rule:") or rule not in KEYPOINT_RULES:
            raise ValueError(f"{where}.keypoints: unknown rule {kp!r}; rules: {', '.join('rule:' + r for r in KEYPOINT_RULES)}")
    elif isinstance(kp, dict) and "keypointnet" in kp:
        if set(kp) != {"keypointnet", "model_id"}:
            raise ValueError(f"{where}.keypoints: a KeypointNet annotation is {{keypointnet: FILE, model_id: ID}}, got keys {sorted(kp)}")
        keypointnet = (base / str(kp["keypointnet"]), str(kp["model_id"]))
    elif isinstance(kp, dict):
        for kid, xyz in kp.items():
            ok = isinstance(kid, int) and isinstance(xyz, list) and len(xyz) == 3 and all(isinstance(v, (int, float)) and np.isfinite(v) for v in xyz)
            if not ok:
                raise ValueError(f"{where}.keypoints: expected id: [x, y, z] (finite numbers), got {kid!r}: {xyz!r}")
            points[int(kid)] = tuple(float(v) for v in xyz)
    elif kp is not None:
        raise ValueError(f"{where}.keypoints: expected a rule name (rule:mug) or a mapping id -> [x, y, z], got {kp!r}")
    collision = d.get("collision", COLLISION_FILE)
    if isinstance(collision, list):
        if not collision or not all(isinstance(c, str) and c for c in collision):
            raise ValueError(f"{where}.collision: expected a file, a non-empty list of part files, or {VHACD!r}, got {collision!r}")
        collision = tuple(collision)
    elif not isinstance(collision, str):
        raise ValueError(f"{where}.collision: expected a file, a non-empty list of part files, or {VHACD!r}, got {collision!r}")
    symmetry = d.get("symmetry")
    if symmetry is not None and symmetry not in SYMMETRY_AXES:
        raise ValueError(f"{where}.symmetry: expected one of {', '.join(SYMMETRY_AXES)}, got {symmetry!r}")
    decl = ObjectDeclaration(
        str(d["name"]), str(d["category"]), base / str(d["folder"]), str(d["up"]), str(d["front"]),
        str(d.get("visual", VISUAL_FILE)), collision, float(d.get("scale", 1.0)), float(d.get("mass", 0.1)), rule, points, symmetry, keypointnet,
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

    parts = () if decl.collision == VHACD else ((decl.collision,) if isinstance(decl.collision, str) else decl.collision)
    for f in (*parts, decl.visual):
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
        annotated = keypointnet_keypoints(*decl.keypointnet) if decl.keypointnet is not None else decl.keypoints
        keypoints = {k: s * (R @ np.asarray(v)) for k, v in annotated.items()}
    return ScannedObject(
        decl.name, decl.folder, R, vertices, np.asarray(mesh.faces, dtype=np.int64), keypoints, np.asarray(samples), decl.mass * s**3, s,
        decl.category, decl.visual, decl.collision, decl.symmetry,
    )


@lru_cache(maxsize=8)
def _cached_declarations(path: str, base: str | None) -> dict[str, ObjectDeclaration]:
    return load_declarations(path, base)


def declarations_file(path: str | Path | None) -> Path:
    """A declaration file: ``path``, a shipped one by name (``scanned``, ``real``), or by default
    the shipped scanned mug and cups."""
    if path is None:
        return SCANNED_OBJECTS_FILE
    return SHIPPED_DECLARATIONS.get(str(path), Path(path))


def declared_objects(path: str | Path | None = None, base: str | Path | None = None, category: str | None = None) -> dict[str, ObjectDeclaration]:
    """The declarations of ``path`` (:func:`declarations_file`; folders under ``base``), only
    those of ``category`` when given."""
    decls = _cached_declarations(str(declarations_file(path)), None if base is None else str(base))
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
    "KEYPOINT_RULES", "REAL_OBJECTS_FILE", "declarations_file", "SCANNED_OBJECTS_FILE", "SHIPPED_DECLARATIONS", "VHACD", "cache_folder", "keypointnet_keypoints", "vhacd_parts", "ObjectDeclaration", "ScannedObject", "axes_rotation", "declared_objects", "load_declarations",
    "load_declared", "load_scanned", "mug_keypoints", "parse_axis",
]
