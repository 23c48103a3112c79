"""Procedural mugs (real size: 8-13 cm tall).

Frame (ShapeNet / KeypointNet): y up, bottom at y = 0, handle toward -z. The wall is one
(straight, possibly tapered) or two (bulged or waisted) tiers of convex wedge segments, the
bottom a convex disk, the handle a chain of small convex tube pieces along a round (C),
squared (D) or ear shaped path in the x = 0 plane.

Keypoints (as in KeypointNet, rim and bottom points on the diagonals): top rim 0 (-x, -z),
1 (+x, -z), 2 (+x, +z), 3 (-x, +z); bottom rim 4-7 likewise; handle top 8 (upper attachment),
middle 9 (farthest point), bottom 10 (lower attachment).
"""

from __future__ import annotations

import numpy as np
import trimesh

from useek.data.synthetic import parts as P
from useek.data.synthetic.base import ParamSampler, PartBuilder, ProceduralShape, assemble_shape

CATEGORY = "mug"

#: azimuth (radians, in the x-z plane, x = r cos a, z = r sin a) of rim ids 0-3 / bottom ids 4-7
DIAGONALS = {0: np.radians(225.0), 1: np.radians(315.0), 2: np.radians(45.0), 3: np.radians(135.0)}
SEGMENTS = 18  # wedges of a straight (one-tier) wall
CURVED_SEGMENTS = 14  # wedges per tier of a curved (two-tier) wall


class Wall:
    """Outer radius profile r(y) of the mug body."""

    def __init__(self, s: ParamSampler) -> None:
        self.height = s.uniform("height", 0.08, 0.13)
        self.r_bottom = s.uniform("bottom_radius", 0.028, 0.055)
        self.r_top = self.r_bottom * s.uniform("taper", 0.75, 1.3)
        self.bulge = s.uniform("bulge", -0.08, 0.12) if s.flag("curved_wall", 0.4) else 0.0
        self.thickness = s.uniform("wall_thickness", 0.003, 0.006)
        self.bottom = s.uniform("bottom_thickness", 0.004, 0.01)

    def radius(self, y: float | np.ndarray) -> np.ndarray:
        """Outer radius at height ``y``."""
        t = np.clip(np.asarray(y, dtype=np.float64) / self.height, 0.0, 1.0)
        return self.r_bottom + (self.r_top - self.r_bottom) * t + self.bulge * self.r_bottom * np.sin(np.pi * t)

    def parts(self) -> list[trimesh.Trimesh]:
        """Wedge tiers of the wall and the bottom disk."""
        tiers = 2 if self.bulge != 0.0 else 1
        segments = SEGMENTS if tiers == 1 else CURVED_SEGMENTS
        ys = np.linspace(0.0, self.height, tiers + 1)
        pieces = []
        for y0, y1 in zip(ys[:-1], ys[1:]):
            lo, hi = y0 - (0.002 if y0 > 0 else 0.0), y1
            ro = (float(self.radius(lo)), float(self.radius(hi)))
            ri = (ro[0] - self.thickness, ro[1] - self.thickness)
            pieces += P.ring_wedges(ri, ro, lo, hi, segments=segments)
        r_in = float(self.radius(self.bottom)) - self.thickness * 0.5
        pieces.append(P.frustum((0.0, 0.0, 0.0), (0.0, self.bottom, 0.0), float(self.radius(0.0)) - 0.3 * self.thickness,
                                r_in, sections=2 * SEGMENTS))
        return pieces


def handle_path(shape: str, u: np.ndarray, y_top: float, y_bot: float, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Handle centre line ``(y, outward distance)`` for u in [0, 1] from the top attachment."""
    span = y_top - y_bot
    if shape == "round":
        a = np.pi * u
        return y_top - span * (1.0 - np.cos(a)) / 2.0, reach * np.sin(a)
    if shape == "square":
        a = np.pi * u
        c, s = np.cos(a), np.sin(a)
        return y_bot + span * (0.5 + 0.5 * np.sign(c) * np.abs(c) ** 0.4), reach * np.abs(s) ** 0.4
    if shape == "ear":
        a = np.pi * u
        return y_top - span * (1.0 - np.cos(a)) / 2.0, reach * np.sin(a) * (1.15 - 0.5 * u)
    raise ValueError(f"unknown handle shape {shape!r}")


def add_handle(s: ParamSampler, b: PartBuilder, wall: Wall) -> None:
    """Handle on the -z side; keypoints 8 (top), 9 (middle/farthest), 10 (bottom)."""
    shape = s.choice("handle_shape", ["round", "square", "ear"], weights=[0.45, 0.35, 0.2])
    span = s.uniform("handle_span", 0.45, 0.8) * wall.height
    center = s.uniform("handle_center", 0.38, 0.6) * wall.height
    y_top = min(center + span / 2.0, wall.height - 0.01)
    y_bot = max(y_top - span, 0.012)
    reach = s.uniform("handle_reach", 0.015, 0.045)
    rr = s.uniform("handle_radius", 0.0035, 0.0065)
    flat = s.uniform("handle_flatness", 1.0, 2.0)  # cross-section width / depth
    u = np.linspace(0.0, 1.0, 9)
    ys, out = handle_path(shape, u, y_top, y_bot, reach)
    surface = -wall.radius(ys) + 0.5 * wall.thickness
    zs = surface - out
    # start and end inside the wall so the handle joins it
    zs[0] += 0.6 * rr
    zs[-1] += 0.6 * rr
    centers = np.stack([np.zeros_like(ys), ys, zs], axis=1)
    radii = np.stack([np.full_like(ys, rr * flat), np.full_like(ys, rr)], axis=1)
    b.add("handle", P.tube_chain(centers, radii, sections=10, hint=(1.0, 0.0, 0.0)))
    k_mid = int(np.argmin(zs))
    b.keypoint(8, (0.0, ys[0] + rr + 0.005, -wall.radius(ys[0] + rr) - 0.004))
    b.keypoint(9, (0.0, ys[k_mid], zs[k_mid] - rr - 0.005))
    b.keypoint(10, (0.0, ys[-1] - rr - 0.005, -wall.radius(ys[-1] - rr) - 0.004))


def generate(seed: int) -> ProceduralShape:
    """Generate the mug of ``seed``."""
    s = ParamSampler(np.random.default_rng(seed))
    b = PartBuilder()
    wall = Wall(s)
    b.add("wall", wall.parts())
    r_mid_top = float(wall.radius(wall.height)) - wall.thickness / 2.0
    for kid, a in DIAGONALS.items():
        b.keypoint(kid, (r_mid_top * np.cos(a), wall.height + 0.005, r_mid_top * np.sin(a)))
        rb = float(wall.radius(0.0))
        b.keypoint(kid + 4, (rb * np.cos(a) * 1.02, -0.002, rb * np.sin(a) * 1.02))
    add_handle(s, b, wall)
    return assemble_shape(CATEGORY, seed, s, b)
