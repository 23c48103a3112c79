"""Unprojection of depth images and fusion of several cameras into one world cloud (pure numpy)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from useek.perception.frames import CameraFrame, Intrinsics


def unproject_depth(depth: np.ndarray, intrinsics: Intrinsics, world_T_camera: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World points (M, 3) float64 of the pixels with depth > 0 (and in ``mask`` when given),
    with their flat pixel indices (M,) ``v * width + u``.

    Example: a 2x2 camera at the origin looking along +z; one pixel has no depth.
        >>> import numpy as np
        >>> from useek.perception import Intrinsics
        >>> depth = np.array([[1.0, 2.0], [0.0, 1.0]])
        >>> points, pixels = unproject_depth(depth, Intrinsics(fx=1, fy=1, cx=0, cy=0, width=2, height=2), np.eye(4))
        >>> pixels.tolist()
        [0, 1, 3]
        >>> points.tolist()
        [[0.0, 0.0, 1.0], [2.0, 0.0, 2.0], [1.0, 1.0, 1.0]]
    """
    valid = np.asarray(depth) > 0
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    flat = np.flatnonzero(valid)
    v, u = np.divmod(flat, intrinsics.width)
    z = np.asarray(depth, dtype=np.float64).reshape(-1)[flat]
    cam = np.stack([(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z], axis=1)
    T = np.asarray(world_T_camera, dtype=np.float64)
    return cam @ T[:3, :3].T + T[:3, 3], flat


@dataclass
class FusedCloud:
    """The fused points (N, 3) float64 of several cameras, each with its camera index and flat pixel index."""

    points: np.ndarray
    camera: np.ndarray
    pixel: np.ndarray


def fuse_frames(frames: Sequence[CameraFrame], use_masks: bool = False) -> FusedCloud:
    """Unproject every camera and concatenate (world frame). With ``use_masks``, only the mask
    pixels of each camera (a camera without a mask contributes nothing)."""
    parts, cams, pixels = [], [], []
    for i, f in enumerate(frames):
        if use_masks and f.mask is None:
            continue
        pts, flat = unproject_depth(f.depth, f.intrinsics, f.world_T_camera, f.mask if use_masks else None)
        parts.append(pts)
        cams.append(np.full(len(flat), i, dtype=np.int32))
        pixels.append(flat)
    if not parts:
        return FusedCloud(np.zeros((0, 3)), np.zeros(0, dtype=np.int32), np.zeros(0, dtype=np.int64))
    return FusedCloud(np.concatenate(parts), np.concatenate(cams), np.concatenate(pixels))


__all__ = ["FusedCloud", "fuse_frames", "unproject_depth"]
