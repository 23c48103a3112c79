"""Procedural toy guitars (0.5-0.7 m long), standing.

Frame (ShapeNet / KeypointNet): y up with the head on top, strings (front) toward +z, bottom of
the body at y = 0. The body outline is the smooth maximum of a lower and an upper lobe
(superellipses, so the waist comes from their overlap); it is built as a stack of thin convex
slabs (rounded-edge cross-sections). Electric bodies are thinner and carry one or two convex
horns. The neck is one convex hull, the headstock a convex slab (optionally angled back), with
optional convex tuning pegs and a bridge.

Keypoints (front face, KeypointNet's sides: "left" is +x): 0 head (top of the headstock), 1
neck-body joint (back of the neck where it meets the body), 2/3 upper body corners +x/-x
(shoulders or horn tips), 4/5 lower body corners +x/-x.
"""

from __future__ import annotations

import numpy as np

from useek.data.synthetic import parts as P
from useek.data.synthetic.base import ParamSampler, PartBuilder, ProceduralShape, assemble_shape

CATEGORY = "guitar"


class Outline:
    """Half-widths of the body outline (lower and upper superellipse lobes)."""

    def __init__(self, s: ParamSampler, body_len: float) -> None:
        ratio = s.uniform("upper_lobe_ratio", 0.55, 0.85)  # vertical radius upper / lower
        sep = s.uniform("lobe_separation", 0.45, 0.85)  # centre distance / (sum of radii)
        self.b_l = body_len / ((1.0 + sep) * (1.0 + ratio))
        self.b_u = ratio * self.b_l
        self.y_l = self.b_l
        self.y_u = self.b_l + sep * (self.b_l + self.b_u)
        self.top = self.y_u + self.b_u
        self.a_l = s.uniform("lower_bout_width", 0.28, 0.5) * body_len
        self.a_u = s.uniform("upper_bout_ratio", 0.62, 0.95) * self.a_l
        self.n_l = s.uniform("lower_lobe_squareness", 1.8, 3.0)
        self.n_u = s.uniform("upper_lobe_squareness", 1.9, 2.5)
        self.asym = s.uniform("body_asymmetry", -0.12, 0.12)

    @staticmethod
    def _lobe(y: np.ndarray, yc: float, a: float, b: float, n: float) -> np.ndarray:
        t = np.clip(np.abs(y - yc) / b, 0.0, 1.0)
        return a * (1.0 - t**n) ** (1.0 / n)

    def half_width(self, y: np.ndarray | float) -> np.ndarray:
        """Half-width at height ``y`` (smooth max of the two lobes)."""
        y = np.asarray(y, dtype=np.float64)
        wl = self._lobe(y, self.y_l, self.a_l, self.b_l, self.n_l)
        wu = self._lobe(y, self.y_u, self.a_u, self.b_u, self.n_u)
        k = 8.0
        return (wl**k + wu**k) ** (1.0 / k)

    def sides(self, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """``(right extent +x, left extent -x)`` at ``y``; ``asym`` widens one side's upper bout."""
        w = self.half_width(y)
        skew = self.asym * np.clip((np.asarray(y) - self.y_l) / (self.top - self.y_l), 0.0, 1.0)
        return w * (1.0 + skew), w * (1.0 - skew)


    def corner(self, side: float, up: float, thick: float) -> np.ndarray:
        """Front-face point of the outline farthest along the diagonal ``(side, up)``.

        ``up = -1`` searches the lower lobe (below its centre), ``up = +1`` the upper lobe (above
        the waist): the body's bottom or upper corner on that side.
        """
        if up < 0:
            ys = np.linspace(0.0, self.y_l, 200)
        else:
            ys = np.linspace(0.5 * (self.y_l + self.y_u), self.top, 200)
        right, left = self.sides(ys)
        xs = right if side > 0 else -left
        k = int(np.argmax(side * xs + up * ys))
        return np.array([float(xs[k]), float(ys[k]), thick / 2.0])


def slab_section(y: float, right: float, left: float, thick: float, bevel: float) -> np.ndarray:
    """Octagonal cross-section (8, 3) of the body at height ``y`` (x from -left to +right)."""
    c = min(bevel, 0.45 * min(right, left))
    hz = thick / 2.0
    pts = [(right, -hz + c), (right, hz - c), (right - c, hz), (-left + c, hz),
           (-left, hz - c), (-left, -hz + c), (-left + c, -hz), (right - c, -hz)]
    return np.array([(x, y, z) for x, z in pts])


def add_body(s: ParamSampler, b: PartBuilder, outline: Outline, thick: float) -> None:
    """The body as a stack of convex slabs following the outline."""
    t = (1.0 - np.cos(np.linspace(0.0, np.pi, 19))) / 2.0
    ys = 0.004 * outline.b_l + t * (outline.top - 0.008 * outline.b_u - 0.004 * outline.b_l)
    right, left = outline.sides(ys)
    bevel = s.uniform("body_edge_bevel", 0.1, 0.3) * thick
    secs = [slab_section(y, r, l, thick, bevel) for y, r, l in zip(ys, right, left)]
    for k in range(len(secs) - 1):
        b.add("body", P.hull(np.vstack([secs[k], secs[k + 1]])))


def add_horns(s: ParamSampler, b: PartBuilder, outline: Outline, thick: float) -> dict[int, np.ndarray]:
    """Electric-guitar horns (convex tilted lobes); returns the upper-corner keypoints."""
    corners = {}
    style = s.choice("horns", ["double", "single"], weights=[0.7, 0.3])
    for side, kid in ((1.0, 2), (-1.0, 3)):
        long_side = side > 0
        if style == "single" and not long_side:
            length = 0.0
        else:
            length = s.uniform(f"horn_length_{'pos' if long_side else 'neg'}", 0.35, 0.8) * outline.b_u
        if length <= 0.0:
            y = outline.y_u + 0.5 * outline.b_u
            right, left = outline.sides(y)
            corners[kid] = np.array([side * (right if side > 0 else left), y, thick / 2.0])
            continue
        width = s.uniform(f"horn_width_{'pos' if long_side else 'neg'}", 0.22, 0.34) * outline.a_u
        tilt = np.radians(s.uniform(f"horn_tilt_{'pos' if long_side else 'neg'}", 0.0, 20.0))
        base = np.array([side * 0.62 * outline.a_u, outline.y_u + 0.15 * outline.b_u])
        axis = np.array([side * np.sin(tilt), np.cos(tilt)])
        normal = np.array([axis[1], -axis[0]])
        ang = np.linspace(0.0, np.pi, 9)
        tip_c = base + axis * length
        pts = [base + normal * width * np.cos(a) - axis * width * 0.8 * np.sin(a) for a in ang]
        pts += [tip_c + normal * width * 0.7 * np.cos(a) + axis * width * 0.7 * np.sin(a) for a in ang]
        poly = np.array(pts)
        b.add("horn", P.extrude(poly, -thick / 2.0, thick / 2.0, axes=(0, 1, 2)))
        tip = tip_c + axis * width * 0.7
        corners[kid] = np.array([tip[0], tip[1] + 0.005, thick / 2.0])
    return corners


def polygon_extent(poly: np.ndarray, y: float, side: float) -> float:
    """Distance from x = 0 to the edge of the convex polygon ``poly`` (M, 2) at height ``y``
    on the ``side`` (+1: +x, -1: -x)."""
    xs = []
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0)):
        if min(y0, y1) <= y <= max(y0, y1) and y1 != y0:
            xs.append(x0 + (x1 - x0) * (y - y0) / (y1 - y0))
    return float(max(xs) if side > 0 else -min(xs))


def add_neck_and_head(s: ParamSampler, b: PartBuilder, top: float, neck_len: float, head_len: float,
                      front: float, body_thick: float) -> None:
    """Neck (id 1 at its back where it meets the body) and headstock (id 0 at its top)."""
    w_body = s.uniform("neck_width", 0.026, 0.04)
    w_nut = w_body * s.uniform("neck_taper", 0.72, 0.92)
    depth = min(s.uniform("neck_thickness", 0.014, 0.024), 0.85 * body_thick)
    y0, y1 = top - 0.05 * neck_len, top + neck_len
    pts = []
    for y, w in ((y0, w_body), (y1, w_nut)):
        pts += [(w / 2.0, y, front), (-w / 2.0, y, front), (0.45 * w, y, front - 0.6 * depth),
                (-0.45 * w, y, front - 0.6 * depth), (0.2 * w, y, front - depth), (-0.2 * w, y, front - depth)]
    b.add("neck", P.hull(pts))
    b.keypoint(1, (0.0, top, front - depth))

    style = s.choice("headstock", ["classic", "inline", "paddle"])
    angle = np.radians(s.uniform("headstock_angle_deg", 0.0, 14.0)) if style != "inline" else 0.0
    head_t = s.uniform("headstock_thickness", 0.008, 0.014)
    flare = s.uniform("headstock_flare", 1.05, 1.7)
    w0, w1 = w_nut, w_nut * flare
    if style == "classic":
        poly = [(-w0 / 2, 0.0), (w0 / 2, 0.0), (w1 / 2, head_len), (-w1 / 2, head_len)]
        top_x = 0.0
    elif style == "inline":
        poly = [(-w0 / 2, 0.0), (w0 / 2, 0.0), (w0 / 2 + 0.1 * w0, 0.35 * head_len),
                (w0 / 2 + 0.5 * w1, head_len), (-w0 / 2, head_len)]
        top_x = 0.25 * w1
    else:
        ang = np.linspace(0.0, np.pi, 9)
        poly = [(-w0 / 2, 0.0), (w0 / 2, 0.0)] + [
            (w1 / 2 * np.cos(a), head_len - w1 / 2 + w1 / 2 * np.sin(a)) for a in ang
        ]
        top_x = 0.0
    R = P.rotation_x(angle)  # tilts the head backwards (toward -z) as it rises
    pivot = np.array([0.0, y1, front - head_t / 2.0 - 0.002])
    local = []
    for x, y in poly:
        for z in (-head_t / 2.0, head_t / 2.0):
            local.append((x, y - 0.012, z))
    b.add("headstock", P.hull(pivot + np.asarray(local) @ R.T))
    if s.flag("tuning_pegs", 0.6):
        n = 3 if style != "inline" else 6
        for k in range(n):
            frac = (k + 0.7) / (n + 0.4)
            for side in ((-1.0, 1.0) if style != "inline" else (-1.0,)):
                half = polygon_extent(np.asarray(poly), frac * head_len, side) - 0.002
                c = pivot + R @ np.array([side * half, frac * head_len - 0.012, 0.0])
                b.add("peg", P.cylinder(c, c + R @ np.array([side * 0.012, 0.0, 0.0]), 0.0035, sections=8))
    b.keypoint(0, pivot + R @ np.array([top_x, head_len - 0.012 + 0.01, head_t / 2.0]))


def generate(seed: int) -> ProceduralShape:
    """Generate the guitar of ``seed``."""
    s = ParamSampler(np.random.default_rng(seed))
    b = PartBuilder()
    total = s.uniform("length", 0.5, 0.7)
    body_len = s.uniform("body_fraction", 0.34, 0.56) * total
    head_len = s.uniform("head_fraction", 0.09, 0.15) * total
    neck_len = total - body_len - head_len
    s.record("body_length", body_len)
    s.record("neck_length", neck_len)
    style = s.choice("style", ["acoustic", "electric"])
    outline = Outline(s, body_len)
    thick = (s.uniform("body_thickness_ratio", 0.15, 0.22) if style == "acoustic"
             else s.uniform("body_thickness_ratio", 0.08, 0.12)) * body_len
    s.record("body_thickness", thick)
    add_body(s, b, outline, thick)
    if style == "electric":
        corners = add_horns(s, b, outline, thick)
    else:
        corners = {2: outline.corner(1.0, 1.0, thick), 3: outline.corner(-1.0, 1.0, thick)}
    for kid, pos in corners.items():
        b.keypoint(kid, pos)
    b.keypoint(4, outline.corner(1.0, -1.0, thick))
    b.keypoint(5, outline.corner(-1.0, -1.0, thick))
    front = thick / 2.0 + s.uniform("fretboard_height", 0.002, 0.006)
    bridge_w = s.uniform("bridge_width", 0.3, 0.55) * outline.a_l
    b.add("bridge", P.box((bridge_w, 0.02 * body_len + 0.006, 2.0 * (front - thick / 2.0) + 0.004),
                          (0.0, outline.y_l * s.uniform("bridge_position", 0.75, 1.05), thick / 2.0)))
    add_neck_and_head(s, b, outline.top, neck_len, head_len, front, thick)
    return assemble_shape(CATEGORY, seed, s, b)
