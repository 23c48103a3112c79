"""The recorded-frames format: one folder holds one scene seen by one or more cameras.

Per camera ``NAME``:

- ``NAME.json``::

    {"intrinsics": {"fx": .., "fy": .., "cx": .., "cy": .., "width": W, "height": H},
     "world_T_camera": [[4 x 4]],      # rigid; camera axes as OpenCV: x right, y down, z forward
     "depth": "NAME_depth.png",        # 16-bit grey PNG, H x W; 0 = no measurement
     "depth_scale": 0.0001,            # metres per depth unit (depth along the optical axis)
     "rgb": "NAME_rgb.png",            # optional, 8-bit RGB, H x W
     "mask": "NAME_mask.png"}          # optional, 8-bit, non-zero = object pixels

The pinhole model: pixel column ``u`` and row ``v`` (integers, origin at the top-left pixel)
see the camera point ``((u - cx) / fx * z, (v - cy) / fy * z, z)``. Every ``*.json`` of the
folder with an ``intrinsics`` key is a camera; other JSON files (a demo, ground truth) are ignored.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Tolerance of the rigidity check of ``world_T_camera`` (orthonormality and last row).
RIGID_TOLERANCE = 1e-5


class FramesError(ValueError):
    """A recorded frame that cannot be read as documented (the message names the file and the problem)."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics (pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (np.isfinite([self.fx, self.fy, self.cx, self.cy]).all() and self.fx > 0 and self.fy > 0):
            raise FramesError(f"intrinsics need finite cx, cy and positive fx, fy; got {self}")
        if self.width < 1 or self.height < 1:
            raise FramesError(f"intrinsics need a positive width and height, got {self.width} x {self.height}")

    def to_dict(self) -> dict[str, float | int]:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width, "height": self.height}

    @classmethod
    def from_dict(cls, data: object, source: str = "intrinsics") -> Intrinsics:
        """Intrinsics from a JSON object.

        Raises:
            FramesError: not an object, a key missing, or a value of the wrong type.
        """
        if not isinstance(data, dict):
            raise FramesError(f"{source}: 'intrinsics' must be an object with fx, fy, cx, cy, width, height")
        missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in data]
        if missing:
            raise FramesError(f"{source}: intrinsics lack {', '.join(missing)}")
        try:
            return cls(float(data["fx"]), float(data["fy"]), float(data["cx"]), float(data["cy"]), _integer(data["width"]), _integer(data["height"]))
        except (TypeError, ValueError) as exc:
            raise FramesError(f"{source}: bad intrinsics ({exc})") from exc


def _integer(value: object) -> int:
    if isinstance(value, bool) or not float(value).is_integer():  # type: ignore[arg-type]
        raise ValueError(f"width and height must be integers, got {value!r}")
    return int(value)  # type: ignore[arg-type]


def check_rigid(matrix: object, source: str = "world_T_camera") -> np.ndarray:
    """``matrix`` as a (4, 4) float64 rigid transform.

    Raises:
        FramesError: not 4x4, not finite, rotation not orthonormal with determinant +1, or last
            row not ``[0, 0, 0, 1]``.
    """
    try:
        T = np.asarray(matrix, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FramesError(f"{source} must be a 4x4 matrix of numbers ({exc})") from exc
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise FramesError(f"{source} must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > RIGID_TOLERANCE or np.linalg.det(R) < 0 or np.abs(T[3] - [0, 0, 0, 1]).max() > RIGID_TOLERANCE:
        raise FramesError(
            f"{source} is not rigid: its rotation must be orthonormal with determinant +1 and its last row [0, 0, 0, 1] "
            f"(|R^T R - I| = {err:.2e}, det = {np.linalg.det(R):.4f}, last row {T[3].tolist()})"
        )
    return T


@dataclass
class CameraFrame:
    """One camera's recording: metric depth (H, W) float64 (0 = no measurement), intrinsics,
    ``world_T_camera`` (4x4, OpenCV axes) and optional RGB (H, W, 3) uint8 and object mask (H, W) bool."""

    name: str
    depth: np.ndarray
    intrinsics: Intrinsics
    world_T_camera: np.ndarray
    rgb: np.ndarray | None = None
    mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.depth = np.asarray(self.depth, dtype=np.float64)
        shape = (self.intrinsics.height, self.intrinsics.width)
        if self.depth.shape != shape:
            raise FramesError(f"camera {self.name}: depth is {self.depth.shape}, the intrinsics say {shape} (height, width)")
        if not np.isfinite(self.depth).all() or (self.depth < 0).any():
            raise FramesError(f"camera {self.name}: depth must be finite and >= 0 (0 = no measurement)")
        self.world_T_camera = check_rigid(self.world_T_camera, f"camera {self.name}: world_T_camera")
        if self.rgb is not None and np.asarray(self.rgb).shape[:2] != shape:
            raise FramesError(f"camera {self.name}: rgb is {np.asarray(self.rgb).shape[:2]}, depth {shape}")
        if self.mask is not None:
            self.mask = np.asarray(self.mask).astype(bool)
            if self.mask.shape != shape:
                raise FramesError(f"camera {self.name}: mask is {self.mask.shape}, depth {shape}")


def _read_png(path: Path, what: str) -> np.ndarray:
    from PIL import Image

    if not path.is_file():
        raise FramesError(f"{path}: the {what} image named by the camera file does not exist")
    try:
        with Image.open(path) as im:
            im.load()
            mode = im.mode
            array = np.asarray(im)
    except OSError as exc:
        raise FramesError(f"{path}: not a readable image ({exc})") from exc
    if what == "depth" and (mode not in ("I;16", "I;16B", "I;16L", "I") or array.dtype.itemsize < 2):
        raise FramesError(f"{path}: a depth PNG must be 16-bit greyscale, got PIL mode {mode!r} ({array.dtype})")
    if what == "depth" and mode == "I" and (array.min() < 0 or array.max() > 65535):
        raise FramesError(f"{path}: a depth PNG must be 16-bit greyscale (values beyond 0..65535)")
    return array


def _camera_json(path: Path) -> object:
    """The parsed JSON of a camera file (the checked reader of :mod:`useek.io`).

    Raises:
        FramesError: missing, not UTF-8 or not JSON (with the line and column).
    """
    from useek.io import read_json

    try:
        return read_json(path, expect=None)
    except (OSError, ValueError) as exc:
        raise FramesError(f"{path}: not a readable JSON file ({exc})") from None


def read_frame(json_path: str | Path) -> CameraFrame:
    """One camera's frame from its JSON file (images named in it, relative to its folder).

    Raises:
        FramesError: a missing key or file, a depth PNG that is not 16-bit, bad intrinsics, a
            depth scale that is not positive, a ``world_T_camera`` that is not rigid.
    """
    path = Path(json_path)
    meta = _camera_json(path)
    if not isinstance(meta, dict):
        raise FramesError(f"{path}: a camera file must hold a JSON object")
    for key in ("intrinsics", "world_T_camera", "depth", "depth_scale"):
        if key not in meta:
            raise FramesError(f"{path}: missing key {key!r}")
    intrinsics = Intrinsics.from_dict(meta["intrinsics"], str(path))
    scale = meta["depth_scale"]
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (np.isfinite(scale) and scale > 0):
        raise FramesError(f"{path}: depth_scale must be a positive number of metres per unit, got {scale!r}")
    for key in ("depth", "rgb", "mask"):
        if meta.get(key) is not None and not isinstance(meta[key], str):
            raise FramesError(f"{path}: {key} must name an image file (a string), got {meta[key]!r}")
    raw = _read_png(path.parent / str(meta["depth"]), "depth")
    if raw.ndim != 2:
        raise FramesError(f"{path.parent / meta['depth']}: a depth PNG must have one channel")
    rgb = mask = None
    if meta.get("rgb"):
        rgb = _read_png(path.parent / str(meta["rgb"]), "rgb")
        if rgb.ndim != 3 or rgb.shape[2] < 3:
            raise FramesError(f"{path.parent / meta['rgb']}: an RGB image must have three channels")
        rgb = rgb[..., :3].astype(np.uint8)
    if meta.get("mask"):
        mask = _read_png(path.parent / str(meta["mask"]), "mask")
        if mask.ndim != 2:
            raise FramesError(f"{path.parent / meta['mask']}: a mask must have one channel")
        mask = mask != 0
    return CameraFrame(path.stem, raw.astype(np.float64) * float(scale), intrinsics, check_rigid(meta["world_T_camera"], f"{path}: world_T_camera"), rgb, mask)


def read_frames(folder: str | Path) -> list[CameraFrame]:
    """Every camera of a recorded scene folder, sorted by name.

    Raises:
        FramesError: no folder, no camera file in it, or a camera that cannot be read.
    """
    root = Path(folder)
    if not root.is_dir():
        raise FramesError(f"{root}: no such scene folder")
    cameras = []
    for path in sorted(root.glob("*.json")):
        meta = _camera_json(path)
        if isinstance(meta, dict) and "intrinsics" in meta:
            cameras.append(read_frame(path))
    if not cameras:
        raise FramesError(f"{root}: no camera file (a *.json with 'intrinsics') in the scene folder")
    return cameras


def depth_units(depth: np.ndarray, depth_scale: float) -> np.ndarray:
    """Metric depth as 16-bit units of ``depth_scale`` metres (rounded; beyond ``65535 *
    depth_scale``, or no measurement: 0)."""
    units = np.rint(np.asarray(depth, dtype=np.float64) / depth_scale)
    units[(units > 65535) | (np.asarray(depth) <= 0)] = 0
    return units.astype(np.uint16)


def write_frames(folder: str | Path, frames: list[CameraFrame], depth_scale: float = 1e-4) -> list[Path]:
    """Write ``frames`` in the documented format; depth is rounded to ``depth_scale`` units
    (depths beyond ``65535 * depth_scale`` are written as 0, no measurement). Returns the JSON paths."""
    from PIL import Image

    if not depth_scale > 0:
        raise FramesError(f"depth_scale must be positive, got {depth_scale}")
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    out = []
    for f in frames:
        Image.fromarray(depth_units(f.depth, depth_scale)).save(root / f"{f.name}_depth.png")
        meta: dict[str, object] = {
            "intrinsics": f.intrinsics.to_dict(),
            "world_T_camera": f.world_T_camera.tolist(),
            "depth": f"{f.name}_depth.png",
            "depth_scale": float(depth_scale),
        }
        if f.rgb is not None:
            Image.fromarray(np.asarray(f.rgb, dtype=np.uint8)[..., :3]).save(root / f"{f.name}_rgb.png")
            meta["rgb"] = f"{f.name}_rgb.png"
        if f.mask is not None:
            Image.fromarray(np.asarray(f.mask, dtype=np.uint8) * 255).save(root / f"{f.name}_mask.png")
            meta["mask"] = f"{f.name}_mask.png"
        path = root / f"{f.name}.json"
        path.write_text(json.dumps(meta, indent=1) + "\n")
        out.append(path)
    return out


__all__ = ["CameraFrame", "FramesError", "Intrinsics", "RIGID_TOLERANCE", "check_rigid", "depth_units", "read_frame", "read_frames", "write_frames"]
