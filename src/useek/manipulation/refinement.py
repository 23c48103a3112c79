"""Grasp refinement on the cloud: a transferred grasp re-centred between the fingers as the demo's was.

A grasp transferred through a frame inherits the frame's error. Along the fingers' closing axis a
centimetre matters: the open fingers of a parallel gripper reach about 4 cm to each side, and a
guitar neck 4-5 cm wide, grasped 1.5 cm off its centre, is caught by one finger's tip and slips out.
The cloud shows where the part between the fingers is. In the gripper frame (y the closing axis, z
the approach, the origin between the fingertips), the points of the slab the finger pads sweep
(``|x| <= half_width``, ``z`` within ``depth`` of the origin, ``|y| <= reach``) span an interval
along y; the grasp keeps the demo's offset from that interval's middle: the demo grasp's offset is
measured once on the demo cloud, and a new grasp is shifted along its own y so that it has the same
offset on the new cloud (by at most ``max_shift``). The extremes, not the mean, locate the part,
since a camera sees one side of it better than the other. Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.geometry.transforms import make_transform
from useek.geometry.validation import as_cloud, as_transform


@dataclass(frozen=True)
class CentringSettings:
    """The slab between the fingers (m, gripper frame) and the largest shift of a grasp."""

    half_width: float = 0.01
    depth: tuple[float, float] = (-0.02, 0.01)
    reach: float = 0.05
    max_shift: float = 0.02
    min_points: int = 10

    def __post_init__(self) -> None:
        if not (self.half_width > 0 and self.reach > 0 and self.max_shift >= 0 and self.depth[0] < self.depth[1] and self.min_points >= 2):
            raise ValueError(f"centring settings need positive half_width and reach, max_shift >= 0, depth low < high and min_points >= 2, got {self}")


def closing_offset(cloud: np.ndarray, grasp: np.ndarray, settings: CentringSettings | None = None) -> float | None:
    """How far (m, along the grasp's own y) the grasp's origin is from the middle of the part
    between the fingers (see the module docstring); None when the slab holds fewer than
    ``min_points`` points."""
    s = settings or CentringSettings()
    G = as_transform(grasp, name="grasp")
    local = (as_cloud(cloud) .astype(np.float64) - G[:3, 3]) @ G[:3, :3]
    inside = (np.abs(local[:, 0]) <= s.half_width) & (local[:, 2] >= s.depth[0]) & (local[:, 2] <= s.depth[1]) & (np.abs(local[:, 1]) <= s.reach)
    if inside.sum() < s.min_points:
        return None
    y = local[inside, 1]
    return float(-(y.min() + y.max()) / 2.0)


def recentred_grasp(grasp: np.ndarray, cloud: np.ndarray, demo_offset: float | None, settings: CentringSettings | None = None) -> tuple[np.ndarray, float]:
    """``(grasp shifted along its y to have the demo's closing offset on this cloud, the shift in
    metres)``; the grasp unchanged (shift 0) when either offset is unknown."""
    s = settings or CentringSettings()
    G = as_transform(grasp, name="grasp")
    offset = closing_offset(cloud, G, s)
    if demo_offset is None or offset is None:
        return G, 0.0
    shift = float(np.clip(offset - demo_offset, -s.max_shift, s.max_shift))
    return G @ make_transform(None, [0.0, -shift, 0.0]), shift


__all__ = ["CentringSettings", "closing_offset", "recentred_grasp"]
