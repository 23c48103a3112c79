"""Procedural knives (0.18-0.35 m long), standing.

Frame (ShapeNet / KeypointNet): y up with the tip on top, the blade in the y-z plane with the
spine toward +z and the cutting edge toward -z, the thin direction along x. The blade is a chain
of convex slices between cross-sections (a flat-ground wedge, thick at the spine, thin at the
edge) whose spine and edge heights follow the tip style; the handle is a chain of convex
rounded sections (bulge, taper, bend, optional pommel); the guard is none, a bolster or a
crossguard (convex boxes).

Keypoints: 0 tip, 1 handle end, 2 blade-handle junction (spine side), 3 blade heel (the edge end
at the junction).
"""

from __future__ import annotations

import numpy as np

from useek.data.synthetic import parts as P
from useek.data.synthetic.base import ParamSampler, PartBuilder, ProceduralShape, assemble_shape

CATEGORY = "knife"

TIP_STYLES = ("chef", "drop", "clip", "spear", "tanto", "blunt", "cleaver")


def blade_profile(style: str, u: np.ndarray, width: float, belly: float) -> tuple[np.ndarray, np.ndarray]:
    """Spine and edge heights ``(z_spine, z_edge)`` along the blade (u: 0 junction, 1 tip).

    Heights are relative to the spine at the junction (z = 0); the edge starts at ``-width``.
    ``belly`` in [0, 1] controls how early the edge sweeps up toward the tip.
    """
    p = 1.5 + 3.5 * (1.0 - belly)  # small power: the edge curves from the heel; large: near the tip
    if style == "chef":
        spine = -0.12 * width * u**3
        edge = -width + (width - 0.12 * width) * u**p
    elif style == "drop":
        spine = -0.45 * width * u**2.5
        edge = -width + 0.55 * width * u**p
    elif style == "clip":
        spine = -0.45 * width * (np.clip(u - 0.6, 0.0, None) / 0.4) ** 1.3
        edge = -width + 0.55 * width * u**p
    elif style == "spear":
        spine = -0.5 * width * u**p
        edge = -width + 0.5 * width * u**p
    elif style == "tanto":
        spine = -0.1 * width * u
        edge = np.where(u < 0.82, -width + 0.05 * width * u, -0.95 * width + 0.85 * width * (u - 0.82) / 0.18)
    elif style == "blunt":
        round_start = 0.8
        t = np.clip((u - round_start) / (1.0 - round_start), 0.0, 1.0)
        half = 0.5 * width * np.sqrt(np.clip(1.0 - t**2, 0.0, 1.0))
        spine = -0.5 * width + np.maximum(half, 0.04 * width)
        edge = -0.5 * width - np.maximum(half, 0.04 * width)
    elif style == "cleaver":
        spine = np.zeros_like(u)
        edge = -width + 0.1 * width * u
    else:
        raise ValueError(f"unknown tip style {style!r}; known: {', '.join(TIP_STYLES)}")
    return spine, edge


def blade_section(y: float, z_spine: float, z_edge: float, thick: float) -> np.ndarray:
    """Flat-ground wedge cross-section (6, 3): full ``thick`` at the spine, ~0.3 mm at the edge."""
    grind = z_spine - 0.35 * (z_spine - z_edge)
    edge_t = 0.0003
    return np.array([(thick / 2, y, z_spine), (-thick / 2, y, z_spine), (thick / 2, y, grind),
                     (-thick / 2, y, grind), (edge_t, y, z_edge), (-edge_t, y, z_edge)])


def add_blade(
    s: ParamSampler, b: PartBuilder, style: str, y0: float, length: float, width: float, spine_z: float
) -> None:
    """Blade from ``y0`` up ``length``; keypoints 0 (tip), 2 (junction, spine) and 3 (heel)."""
    belly = s.uniform("edge_belly", 0.0, 1.0)
    bend = s.uniform("blade_curvature", -0.06, 0.1) * length
    thick = s.uniform("blade_thickness", 0.0018, 0.004)
    u = np.linspace(0.0, 1.0, 13)
    spine, edge = blade_profile(style, u, width, belly)
    offset = spine_z + bend * u**2
    min_gap = 0.0012
    z_s, z_e = spine + offset, np.minimum(edge + offset, spine + offset - min_gap)
    ys = y0 + u * length
    taper = 1.0 - 0.5 * u  # the blade thins toward the tip
    secs = [blade_section(y, zs, ze, thick * t) for y, zs, ze, t in zip(ys, z_s, z_e, taper)]
    for k in range(len(secs) - 1):
        b.add("blade", P.hull(np.vstack([secs[k], secs[k + 1]])))
    b.keypoint(0, (0.0, ys[-1] + 0.01, 0.5 * (z_s[-1] + z_e[-1])))
    b.keypoint(2, (0.0, y0 + 0.002, z_s[0] + 0.002))
    b.keypoint(3, (0.0, y0 + 0.002, z_e[0] - 0.002))


def add_handle(s: ParamSampler, b: PartBuilder, length: float, height: float, width: float) -> None:
    """Handle from y = -length to 0 (keypoint 1 at its end), with an optional pommel."""
    bulge = s.uniform("handle_bulge", -0.1, 0.25)
    taper = s.uniform("handle_taper", -0.15, 0.2)
    bend = s.uniform("handle_bend", -0.08, 0.08) * length
    square = s.flag("square_handle", 0.3)
    u = np.linspace(0.0, 1.0, 7)  # 0 at the end, 1 at the junction
    scale = 1.0 + bulge * np.sin(np.pi * u) - taper * (1.0 - u)
    ys = -length + u * length
    zs = bend * (1.0 - u) ** 2
    sections = 4 if square else 12
    centers = np.stack([np.zeros_like(ys), ys, zs], axis=1)
    radii = np.stack([height / 2.0 * scale, width / 2.0 * scale], axis=1)
    b.add("handle", P.tube_chain(centers, radii, sections=sections, hint=(0.0, 0.0, 1.0)))
    if s.flag("pommel", 0.3):
        r = np.array([width * 0.6, 0.006, height * 0.6]) * max(scale[0], 0.8)
        b.add("pommel", P.ellipsoid((0.0, -length, zs[0]), r, subdivisions=1))
        b.keypoint(1, (0.0, -length - r[1] - 0.01, zs[0]))
    else:
        b.keypoint(1, (0.0, -length - 0.01, zs[0]))


def add_guard(s: ParamSampler, b: PartBuilder, width: float, spine_z: float, handle_h: float, handle_w: float) -> float:
    """Guard at the junction; returns its height (the blade starts on top of it)."""
    kind = s.choice("guard", ["none", "bolster", "crossguard"], weights=[0.45, 0.3, 0.25])
    if kind == "none":
        return 0.0
    low = min(spine_z - width, -handle_h / 2.0)
    high = max(spine_z, handle_h / 2.0)
    if kind == "bolster":
        h = s.uniform("guard_height", 0.006, 0.016)
        b.add("guard", P.box((handle_w * 1.05, h + 0.002, high - low), (0.0, h / 2.0 - 0.001, (high + low) / 2.0)))
    else:
        h = s.uniform("guard_height", 0.004, 0.01)
        reach = s.uniform("guard_reach", 0.008, 0.025)
        b.add("guard", P.box((handle_w * 1.2, h + 0.002, high - low + 2 * reach), (0.0, h / 2.0 - 0.001, (high + low) / 2.0)))
    return h


def generate(seed: int) -> ProceduralShape:
    """Generate the knife of ``seed``."""
    s = ParamSampler(np.random.default_rng(seed))
    b = PartBuilder()
    total = s.uniform("length", 0.18, 0.35)
    blade_len = s.uniform("blade_fraction", 0.45, 0.72) * total
    handle_len = total - blade_len
    s.record("blade_length", blade_len)
    s.record("handle_length", handle_len)
    width = float(np.clip(s.uniform("blade_width_ratio", 0.08, 0.34) * blade_len, 0.012, 0.075))
    s.record("blade_width", width)
    handle_h = s.uniform("handle_height", 0.015, 0.03)
    handle_w = min(s.uniform("handle_width", 0.5, 0.85) * handle_h, 0.022)
    s.record("handle_width_abs", handle_w)
    style = s.choice("tip_style", list(TIP_STYLES), weights=[3, 2, 2, 1, 1, 1, 1])
    if style == "cleaver":
        width = s.record("blade_width", min(1.5 * width, 0.09))
    if style == "spear":  # daggers: the blade is centred on the handle
        spine_z = s.uniform("spine_offset", 0.4, 0.6) * width
    else:
        spine_z = s.uniform("spine_offset", 0.0, 0.9) * handle_h
    add_handle(s, b, handle_len, handle_h, handle_w)
    guard_h = add_guard(s, b, width, spine_z, handle_h, handle_w)
    add_blade(s, b, style, guard_h - 0.001, blade_len - guard_h, width, spine_z)
    return assemble_shape(CATEGORY, seed, s, b)
