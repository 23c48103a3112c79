"""Real scanned mugs and cups (``../shared/data/scanned_objects``) as simulator instances.

The scans are metric meshes with z up and no keypoint annotation. Each is brought into the mug
category's canonical frame (y up, handle toward -z, as the procedural mugs) by a fixed rotation,
and annotated by a geometric rule, since nobody labelled them:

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

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from useek.data.synthetic.mug import DIAGONALS

#: scanned name -> sign of the file's x axis that points to the handle
SCANNED_MUGS = {"mug": -1.0, "blue_cup": 1.0, "green_cup": 1.0}
COLLISION_FILE = "collision.obj"
VISUAL_FILE = "textured.obj"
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

    @property
    def collision_file(self) -> Path:
        return self.folder / COLLISION_FILE

    @property
    def visual_file(self) -> Path:
        return self.folder / VISUAL_FILE


def canonical_rotation(handle_sign: float) -> np.ndarray:
    """Rotation from a z-up scan whose handle points along ``handle_sign`` x to the mug frame
    (y up, handle toward -z)."""
    y = np.array([0.0, 0.0, 1.0])  # file z is up
    z = np.array([-handle_sign, 0.0, 0.0])  # the handle is at -z
    x = np.cross(y, z)
    return np.stack([x, y, z])  # rows: the file's coordinates of the category axes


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


def load_scanned(root: str | Path, name: str, scale: float = 1.0, surface_points: int = 3000) -> ScannedObject:
    """A scanned mug or cup in the mug category frame, annotated by :func:`mug_keypoints`,
    uniformly scaled by ``scale`` (the Panda's fingers open 8 cm; the scanned mug is 9.3 cm
    wide). Its mass (0.1 kg, from the scan's URDF) scales with the volume.

    Raises:
        ValueError: ``name`` is not a known scanned mug or cup, or the scale is not positive.
        FileNotFoundError: its files are missing under ``root``.
    """
    import trimesh

    if name not in SCANNED_MUGS:
        raise ValueError(f"unknown scanned object {name!r}; known: {', '.join(SCANNED_MUGS)}")
    folder = Path(root) / name
    for f in (COLLISION_FILE, VISUAL_FILE):
        if not (folder / f).is_file():
            raise FileNotFoundError(f"scanned object file missing: {folder / f}")
    if not scale > 0:
        raise ValueError(f"scale must be positive, got {scale}")
    R = canonical_rotation(SCANNED_MUGS[name])
    mesh = trimesh.load(folder / VISUAL_FILE, force="mesh")
    vertices = scale * np.asarray(mesh.vertices, dtype=np.float64) @ R.T
    samples = scale * trimesh.sample.sample_surface(mesh, surface_points, seed=0)[0] @ R.T
    return ScannedObject(name, folder, R, vertices, np.asarray(mesh.faces, dtype=np.int64), mug_keypoints(samples), np.asarray(samples), 0.1 * scale**3, float(scale))


__all__ = ["SCANNED_MUGS", "ScannedObject", "canonical_rotation", "load_scanned", "mug_keypoints"]
