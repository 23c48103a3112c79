"""Geometric keypoint rules for declared objects that nobody annotated: surface samples in the
category frame -> semantic id -> position. They give the ground truth that scores episodes
(methods see camera clouds, never these). Each rule follows the category frame of the procedural
shapes and KeypointNet (y up; see ``../shared/DESIGN.md``).

- ``mug``: the body axis is the vertical line through the centre of the body's circle, found on
  the horizontal axis across the handle (mid-range) and along it (the far side from the handle
  plus the body radius); rim keypoints (0-3) sit on the top rim at the diagonals (half a wall
  inside the outer radius), bottom keypoints (4-7) on the base circle at the diagonals; handle
  keypoints: top (8) and bottom (10) are the highest and lowest handle points, middle (9) the
  handle point farthest from the axis.
- ``cup``: a mug with no handle: rim and bottom as ``mug`` about the centre of the footprint, and
  the handle keypoints (8-10) put on the body's -z side at a third, half and two thirds of its
  height (a cup turned about its axis is the same cup: declare it ``symmetry: y``, and its
  heading does not count in the score).
- ``knife`` (tip at +y, spine at +z, flat normal along x): tip (0) the highest point, handle end
  (1) the centre of the lowest 1 % of the length; the blade begins where the thickness along x
  drops below 60 % of the handle's (scanning from the handle end); at that junction the heel (3)
  is the lowest-z point and the spine junction (2) the highest-z one.
- ``airplane`` (nose at -z, tail at +z, wings along x): nose (0) and tail (2) the lowest- and
  highest-z points within 5 % of the span of the fuselage's centre line (x = mid-span), the
  wingtips (3 at -x, 5 at +x) the extreme points along x, and the wing roots (4, 6) a tenth of
  the span from the centre line, at the wingtips' height and depth.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from useek.data.synthetic.mug import DIAGONALS

#: a point is on the handle when its distance from the body axis exceeds the radius by this factor
HANDLE_MARGIN = 1.12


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


def cup_keypoints(points: np.ndarray) -> dict[int, np.ndarray]:
    """The ``cup`` rule of the module docstring on surface samples (N, 3) in the mug frame."""
    P = np.asarray(points, dtype=np.float64)
    lo, hi = P.min(axis=0), P.max(axis=0)
    cx, cz = 0.5 * (lo[0] + hi[0]), 0.5 * (lo[2] + hi[2])
    radius = 0.25 * ((hi[0] - lo[0]) + (hi[2] - lo[2]))
    top, bottom = hi[1], lo[1]
    near_top = P[P[:, 1] > top - 0.05 * (top - bottom)]
    wall = float(np.clip(radius - np.percentile(np.hypot(near_top[:, 0] - cx, near_top[:, 2] - cz), 10), 0.0, 0.3 * radius))
    near_bottom = P[P[:, 1] < bottom + 0.05 * (top - bottom)]
    r_bottom = float(np.percentile(np.hypot(near_bottom[:, 0] - cx, near_bottom[:, 2] - cz), 95))
    kp: dict[int, np.ndarray] = {}
    for kid, a in DIAGONALS.items():
        kp[kid] = np.array([cx + (radius - wall / 2) * np.cos(a), top, cz + (radius - wall / 2) * np.sin(a)])
        kp[kid + 4] = np.array([cx + r_bottom * np.cos(a), bottom, cz + r_bottom * np.sin(a)])
    for kid, f in zip((8, 9, 10), (2 / 3, 1 / 2, 1 / 3)):
        kp[kid] = np.array([cx, bottom + f * (top - bottom), cz - radius])
    return kp


def knife_keypoints(points: np.ndarray) -> dict[int, np.ndarray]:
    """The ``knife`` rule of the module docstring on surface samples (N, 3) in the knife frame.

    Raises:
        ValueError: no junction found (the thickness never drops along the length).
    """
    P = np.asarray(points, dtype=np.float64)
    lo, hi = P[:, 1].min(), P[:, 1].max()
    length = hi - lo
    bins = np.linspace(lo, hi, 51)
    slab = np.clip(np.digitize(P[:, 1], bins) - 1, 0, 49)
    thick = np.array([np.ptp(P[slab == i, 0]) if (slab == i).sum() > 2 else 0.0 for i in range(50)])
    handle = float(np.median(thick[:10][thick[:10] > 0])) if (thick[:10] > 0).any() else 0.0
    thin = np.flatnonzero((thick < 0.6 * handle) & (np.arange(50) >= 5))
    if not handle > 0 or len(thin) == 0:
        raise ValueError("no blade-handle junction found: the thickness along x never drops below 60 % of the handle's")
    at = P[np.abs(P[:, 1] - bins[thin[0]]) <= 0.02 * length]
    return {
        0: P[np.argmax(P[:, 1])],
        1: P[P[:, 1] <= lo + 0.01 * length].mean(axis=0),
        2: at[np.argmax(at[:, 2])],
        3: at[np.argmin(at[:, 2])],
    }


def airplane_keypoints(points: np.ndarray) -> dict[int, np.ndarray]:
    """The ``airplane`` rule of the module docstring on surface samples (N, 3) in the airplane frame."""
    P = np.asarray(points, dtype=np.float64)
    lo, hi = P.min(axis=0), P.max(axis=0)
    span, mid = hi[0] - lo[0], 0.5 * (lo[0] + hi[0])
    line = P[np.abs(P[:, 0] - mid) <= 0.05 * span]
    left, right = P[np.argmin(P[:, 0])], P[np.argmax(P[:, 0])]
    height, depth = 0.5 * (left[1] + right[1]), 0.5 * (left[2] + right[2])
    return {
        0: line[np.argmin(line[:, 2])],
        2: line[np.argmax(line[:, 2])],
        3: left,
        5: right,
        4: np.array([mid - 0.1 * span, height, depth]),
        6: np.array([mid + 0.1 * span, height, depth]),
    }


#: keypoint rules a declaration may name (``keypoints: rule:<name>``)
KEYPOINT_RULES: dict[str, Callable[[np.ndarray], dict[int, np.ndarray]]] = {
    "mug": mug_keypoints, "cup": cup_keypoints, "knife": knife_keypoints, "airplane": airplane_keypoints,
}


__all__ = ["HANDLE_MARGIN", "KEYPOINT_RULES", "airplane_keypoints", "cup_keypoints", "knife_keypoints", "mug_keypoints"]
