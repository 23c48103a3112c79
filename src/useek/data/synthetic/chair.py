"""Procedural toy chairs (0.2-0.4 m tall).

Frame (ShapeNet / KeypointNet): y up, floor at y = 0, front toward -z. The seat is a convex
slab (square or round), the back a solid panel, slats or rails (convex boxes tilted about the
back-seat joint), the base four straight or splayed legs (optionally with stretchers) or a
swivel column with four spokes (optionally on casters); optional arm rests.

Keypoints (KeypointNet's sides: "left" is +x): 0/1 back top +x/-x, 2/3 back-seat joint +x/-x,
4/5 seat front +x/-x, feet 17 (+x, front), 18 (+x, back), 19 (-x, back), 20 (-x, front); for a
swivel base the feet are the ends of the four spokes.
"""

from __future__ import annotations

import numpy as np

from useek.data.synthetic import parts as P
from useek.data.synthetic.base import ParamSampler, PartBuilder, ProceduralShape, assemble_shape

CATEGORY = "chair"

#: foot id per (x sign, z sign): KeypointNet's legs 17 (+x, -z), 18 (+x, +z), 19 (-x, +z), 20 (-x, -z)
FOOT_IDS = {(1, -1): 17, (1, 1): 18, (-1, 1): 19, (-1, -1): 20}

#: superellipse exponent of each seat outline (|x/a|^n + |z/b|^n = 1); None is a rectangle
SEAT_EXPONENT = {"square": None, "rounded": 8.0, "round": 2.0}


def seat_half_depth(shape: str, half_width: float, half_depth: float, x: float) -> float:
    """Half-depth of the seat outline at lateral position ``x``."""
    n = SEAT_EXPONENT[shape]
    if n is None:
        return half_depth
    return half_depth * max(1.0 - (abs(x) / half_width) ** n, 0.0) ** (1.0 / n)


def add_seat(s: ParamSampler, b: PartBuilder, width: float, depth: float, top: float) -> tuple[float, str]:
    """Seat slab with its top at ``top``; returns its thickness and shape. Keypoints 4/5."""
    thick = s.uniform("seat_thickness", 0.006, 0.022)
    shape = s.choice("seat_shape", ["square", "rounded", "round"], weights=[0.5, 0.3, 0.2])
    hw, hd = width / 2.0, depth / 2.0
    if shape == "square":
        b.add("seat", P.box((width, thick, depth), (0.0, top - thick / 2.0, 0.0)))
        corners = {1: (hw, -hd), -1: (-hw, -hd)}
    else:
        t = np.linspace(0.0, 2.0 * np.pi, 28, endpoint=False)
        power = 2.0 / SEAT_EXPONENT[shape]
        cx, cz = np.cos(t), np.sin(t)
        poly = np.stack([hw * np.sign(cx) * np.abs(cx) ** power, hd * np.sign(cz) * np.abs(cz) ** power], axis=1)
        b.add("seat", P.extrude(poly, top - thick, top, axes=(0, 2, 1)))
        a = np.radians(225.0 if shape == "round" else 240.0)
        corners = {1: (hw * abs(np.cos(a)) ** power, -hd * abs(np.sin(a)) ** power)}
        corners[-1] = (-corners[1][0], corners[1][1])
    for side, kid in ((1, 4), (-1, 5)):
        x, z = corners[side]
        b.keypoint(kid, (x, top + 0.01, z))
    return thick, shape


def add_back(
    s: ParamSampler, b: PartBuilder, width: float, depth: float, seat_top: float, height: float, seat: str
) -> None:
    """Back rest from the seat's rear edge up ``height``, tilted backwards. Keypoints 0-3."""
    max_ratio = {"square": 1.0, "rounded": 0.95, "round": 0.8}[seat]
    bw = width * s.uniform("back_width_ratio", 0.75, 1.0) * max_ratio
    thick = s.uniform("back_thickness", 0.006, 0.02)
    tilt = np.radians(s.uniform("back_tilt_deg", 0.0, 24.0))
    style = s.choice("back_style", ["panel", "slats", "rails", "frame"])
    z_edge = seat_half_depth(seat, width / 2.0, depth / 2.0, bw / 2.0)
    pivot = np.array([0.0, seat_top, z_edge - thick / 2.0])
    R = P.rotation_x(tilt)  # +tilt leans the top toward +z (backwards)

    def piece(size: tuple[float, float, float], center: tuple[float, float, float]) -> None:
        c = pivot + R @ np.asarray(center, dtype=np.float64)
        b.add("back", P.box(size, c, R))

    post = min(thick * 1.6, 0.02) if style != "panel" else 0.0
    below = 0.5 * thick  # reach into the seat so the parts overlap
    if style == "panel":
        piece((bw, height + below, thick), (0.0, (height - below) / 2.0, 0.0))
    else:
        rail_h = s.uniform("back_rail_height", 0.12, 0.3) * height
        for side in (-1.0, 1.0):
            piece((post, height + below, thick), (side * (bw - post) / 2.0, (height - below) / 2.0, 0.0))
        piece((bw, rail_h, thick), (0.0, height - rail_h / 2.0, 0.0))
        inner = bw - 2.0 * post
        if style == "slats":
            n = s.integer("back_slats", 2, 5)
            slat_w = inner / (2.0 * n + 1.0)
            for k in range(n):
                x = -inner / 2.0 + slat_w * (2 * k + 1.5)
                piece((slat_w, height - rail_h + below, 0.7 * thick), (x, (height - rail_h - below) / 2.0, 0.0))
        elif style == "rails":
            n = s.integer("back_rails", 1, 3)
            for k in range(n):
                y = (k + 1) * (height - rail_h) / (n + 1)
                piece((inner + post, 0.6 * rail_h, 0.7 * thick), (0.0, y, 0.0))
    for side, top_id, joint_id in ((1.0, 0, 2), (-1.0, 1, 3)):
        top = pivot + R @ np.array([side * bw / 2.0, height, -thick / 2.0])
        b.keypoint(top_id, top + np.array([side * 0.003, 0.003, -0.003]))
        b.keypoint(joint_id, (side * (bw / 2.0 - max(post, 0.3 * thick) / 2.0), seat_top, pivot[2] - thick / 2.0))


def add_legs(s: ParamSampler, b: PartBuilder, width: float, depth: float, underside: float, seat: str) -> None:
    """Four legs from the seat's underside to the floor (ids 17-20 at the feet)."""
    reach = {"square": 1.0, "rounded": 0.88, "round": 0.66}[seat]
    thick = s.uniform("leg_thickness", 0.006, 0.02)
    inset = s.uniform("leg_inset", 0.0, 0.18)
    splay = s.uniform("leg_splay", 0.0, 0.15) * underside
    round_legs = s.flag("round_legs", 0.4)
    taper = s.uniform("leg_taper", 0.55, 1.0)
    stretchers = s.flag("stretchers", 0.35)
    feet = {}
    for (sx, sz), kid in FOOT_IDS.items():
        top = np.array([sx * (width / 2.0 - thick / 2.0) * (1 - inset) * reach, underside + 0.003,
                        sz * (depth / 2.0 - thick / 2.0) * (1 - inset) * reach])
        foot = top * np.array([1.0, 0.0, 1.0]) + np.array([sx * splay, 0.0, sz * splay])
        if round_legs:
            b.add("leg", P.frustum(top, foot, thick / 2.0, taper * thick / 2.0, sections=10))
        else:
            sq = np.array([[u, 0.0, v] for u in (-0.5, 0.5) for v in (-0.5, 0.5)])
            b.add("leg", P.hull(np.vstack([top + sq * thick, foot + sq * taper * thick])))
        feet[(sx, sz)] = (top, foot)
        b.keypoint(kid, foot + np.array([0.0, -0.01, 0.0]))
    if stretchers:
        h = s.uniform("stretcher_height", 0.15, 0.45)
        for a, c in (((1, -1), (1, 1)), ((-1, -1), (-1, 1)), ((1, -1), (-1, -1)), ((1, 1), (-1, 1))):
            pa = feet[a][1] + h * (feet[a][0] - feet[a][1])
            pc = feet[c][1] + h * (feet[c][0] - feet[c][1])
            b.add("stretcher", P.cylinder(pa, pc, 0.3 * thick * taper, sections=8))


def add_swivel(s: ParamSampler, b: PartBuilder, width: float, depth: float, underside: float) -> None:
    """Central column with four diagonal spokes (ids 17-20 at the spoke ends)."""
    reach = s.uniform("spoke_reach", 0.42, 0.62) * np.hypot(width, depth)
    col_r = s.uniform("column_radius", 0.006, 0.014)
    casters = s.flag("casters", 0.6)
    caster_r = 0.012 * min(1.0, underside / 0.12) if casters else 0.0
    spoke_t = s.uniform("spoke_thickness", 0.006, 0.012)
    hub_y = 2.0 * caster_r + spoke_t
    b.add("column", P.cylinder((0.0, hub_y - spoke_t, 0.0), (0.0, underside + 0.003, 0.0), col_r, sections=14))
    b.add("column", P.cylinder((0.0, underside - 0.006, 0.0), (0.0, underside + 0.003, 0.0), 1.5 * col_r + 0.01, sections=16))
    for (sx, sz), kid in FOOT_IDS.items():
        d = np.array([sx, 0.0, sz]) / np.sqrt(2.0)
        end = d * reach + np.array([0.0, 2.0 * caster_r + spoke_t / 2.0, 0.0])
        start = np.array([0.0, hub_y + 0.25 * spoke_t, 0.0])
        b.add("spoke", P.frustum(start, end, (spoke_t * 0.75, spoke_t), (spoke_t / 2.0, spoke_t * 0.6),
                                 sections=8, hint=(0.0, 1.0, 0.0)))
        if casters:
            b.add("caster", P.ellipsoid(end - np.array([0.0, caster_r + 0.2 * spoke_t, 0.0]),
                                        (0.6 * caster_r, caster_r, caster_r), subdivisions=1))
            b.keypoint(kid, end - np.array([0.0, 2.0 * caster_r + spoke_t, 0.0]))
        else:
            b.keypoint(kid, end + d * 0.01)


def add_arms(
    s: ParamSampler, b: PartBuilder, width: float, depth: float, seat_top: float, back_height: float, seat: str
) -> None:
    """Optional arm rests: a front post and a horizontal rest on each side."""
    if not s.flag("arms", 0.3):
        return
    h = s.uniform("arm_height", 0.3, 0.55) * back_height
    t = s.uniform("arm_thickness", 0.006, 0.014)
    reach = {"square": 1.0, "rounded": 0.92, "round": 0.8}[seat]
    x = reach * (width / 2.0 - t / 2.0)
    zd = seat_half_depth(seat, width / 2.0, depth / 2.0, x + t / 2.0)
    for side in (-1.0, 1.0):
        b.add("arm", P.box((t, h + 0.004, t), (side * x, seat_top + (h - 0.004) / 2.0, -zd + 0.8 * t)))
        b.add("arm", P.box((1.6 * t, 0.8 * t, 2.0 * zd), (side * x, seat_top + h, 0.0)))


def generate(seed: int) -> ProceduralShape:
    """Generate the chair of ``seed``."""
    s = ParamSampler(np.random.default_rng(seed))
    b = PartBuilder()
    height = s.uniform("height", 0.2, 0.4)
    seat_top = s.uniform("seat_height_ratio", 0.33, 0.62) * height
    width = s.uniform("seat_width_ratio", 0.4, 0.95) * height
    depth = s.uniform("seat_depth_ratio", 0.75, 1.3) * width
    s.record("seat_height", seat_top)
    s.record("seat_width", width)
    s.record("seat_depth", depth)
    thick, seat = add_seat(s, b, width, depth, seat_top)
    back_height = height - seat_top
    add_back(s, b, width, depth, seat_top, back_height, seat)
    base = s.choice("base", ["legs", "swivel"], weights=[0.75, 0.25])
    if base == "legs":
        add_legs(s, b, width, depth, seat_top - thick, seat)
    else:
        add_swivel(s, b, width, depth, seat_top - thick)
    add_arms(s, b, width, depth, seat_top, back_height, seat)
    return assemble_shape(CATEGORY, seed, s, b)
