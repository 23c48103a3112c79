"""Procedural airplane models (table-top scale, 0.25-0.5 m span).

Frame (ShapeNet / KeypointNet): y up, nose toward -z, left wing toward -x. The fuselage is a
chain of convex frusta, each wing, tailplane half and the fin a convex hull of two airfoil
sections; engines are convex nacelles on convex pylons.

Keypoints: 0 nose, 1 top of the fore body (cockpit), 2 tail end of the fuselage, 3/5 left/right
wingtips, 4/6 left/right wing roots (leading edge at the fuselage), 7/8 left/right tailplane
tips, 9 fin top.
"""

from __future__ import annotations

import numpy as np
import trimesh

from useek.data.synthetic import parts as P
from useek.data.synthetic.base import ParamSampler, PartBuilder, ProceduralShape, assemble_shape

CATEGORY = "airplane"


class Fuselage:
    """Radius and centre-height profile of the fuselage along z (nose at ``z0``)."""

    def __init__(self, s: ParamSampler, length: float, radius: float) -> None:
        self.length, self.radius = length, radius
        self.z0 = -length / 2.0
        self.nose_len = s.uniform("nose_fraction", 0.07, 0.22) * length
        self.nose_power = s.uniform("nose_bluntness", 0.3, 0.8)
        self.nose_drop = s.uniform("nose_drop", 0.0, 0.35) * radius
        self.tail_len = s.uniform("tail_cone_fraction", 0.22, 0.42) * length
        self.tail_radius = s.uniform("tail_end_radius", 0.12, 0.4) * radius
        self.tail_rise = s.uniform("tail_upsweep", 0.2, 0.9) * (radius - self.tail_radius)
        self.height_ratio = s.uniform("fuselage_height_ratio", 1.0, 1.2)

    def profile(self, z: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(radius, centre y)`` at axial position ``z``."""
        t = np.clip(np.asarray(z, dtype=np.float64) - self.z0, 0.0, self.length)
        nose = np.clip(t / self.nose_len, 0.0, 1.0)
        tail = np.clip((t - (self.length - self.tail_len)) / self.tail_len, 0.0, 1.0)
        r = self.radius * (1.0 - (1.0 - nose) ** 2) ** self.nose_power
        r = r - (self.radius - self.tail_radius) * tail**1.5
        y = -self.nose_drop * (1.0 - nose) ** 2 + self.tail_rise * tail**1.5
        return r, y

    def top(self, z: float) -> np.ndarray:
        """Point on top of the fuselage at ``z``."""
        r, y = self.profile(z)
        return np.array([0.0, float(y + r * self.height_ratio), z])

    def side_x(self, z: float, y: float) -> float:
        """Half-width of the fuselage at axial ``z`` and height ``y``."""
        r, yc = self.profile(z)
        dy = min(abs(y - float(yc)) / (float(r) * self.height_ratio + 1e-9), 0.95)
        return float(r) * float(np.sqrt(1.0 - dy**2))

    def parts(self) -> list[trimesh.Trimesh]:
        """The fuselage as a chain of convex frusta."""
        t = np.concatenate(
            [
                np.linspace(0.0, 1.0, 6)[:-1] ** 1.6 * self.nose_len,
                np.linspace(self.nose_len, self.length - self.tail_len, 3)[:-1],
                self.length - self.tail_len + np.linspace(0.0, 1.0, 5) * self.tail_len,
            ]
        )
        z = self.z0 + t
        r, y = self.profile(z)
        r = np.maximum(r, 0.0)
        r[0] = 0.0 if self.nose_power > 0.55 else 0.12 * self.radius
        centers = np.stack([np.zeros_like(z), y, z], axis=1)
        radii = np.stack([r * self.height_ratio, r], axis=1)
        return P.tube_chain(centers, radii, sections=14, hint=(0.0, 1.0, 0.0), overlap=0.0)


def airfoil(chord: float, thickness: float) -> np.ndarray:
    """Convex airfoil-like polygon (M, 2) in (chordwise from the leading edge, up)."""
    x = np.array([0.0, 0.06, 0.3, 0.7, 1.0, 1.0, 0.7, 0.3, 0.06])
    y = np.array([0.0, 0.35, 0.5, 0.3, 0.04, -0.04, -0.2, -0.35, -0.25])
    return np.stack([x * chord, y * thickness], axis=1)


def lifting_surface(
    root_le: np.ndarray, root_chord: float, tip_le: np.ndarray, tip_chord: float, tc: float, vertical: bool = False
) -> trimesh.Trimesh:
    """Convex hull of a root and a tip airfoil section (leading edges given, chord along +z).

    ``vertical`` puts the section thickness along x (a fin) instead of y (a wing).
    """
    pts = []
    for le, chord in ((root_le, root_chord), (tip_le, tip_chord)):
        sec = airfoil(chord, max(tc * chord, 0.003))
        for zc, th in sec:
            offset = np.array([th, 0.0, zc]) if vertical else np.array([0.0, th, zc])
            pts.append(np.asarray(le) + offset)
    return P.hull(pts)


def add_wings(s: ParamSampler, b: PartBuilder, fus: Fuselage) -> dict[str, float]:
    """Main wings (ids 3-6); returns geometry the engines need."""
    span = float(s.params["wing_span"])
    taper = s.uniform("wing_taper", 0.12, 0.85)
    aspect = s.uniform("wing_aspect_ratio", 3.0, 10.0)
    sweep = np.radians(s.uniform("wing_sweep_deg", 0.0, 42.0))
    dihedral = np.radians(s.uniform("wing_dihedral_deg", -4.0, 8.0))
    tc = s.uniform("wing_thickness_ratio", 0.06, 0.14)
    mount = s.choice("wing_mount", ["low", "mid", "high"])
    root_chord = min(2.0 * span / (aspect * (1.0 + taper)), 0.55 * fus.length)
    s.record("wing_root_chord", root_chord)
    center = fus.z0 + s.uniform("wing_position", 0.3, 0.6) * fus.length
    root_le_z = float(np.clip(center - root_chord / 2.0, fus.z0 + 0.6 * fus.nose_len, None))
    r_mid, y_mid = fus.profile(root_le_z + root_chord / 2.0)
    y_root = float(y_mid) + {"low": -0.65, "mid": 0.0, "high": 0.65}[mount] * float(r_mid) * fus.height_ratio
    half = span / 2.0
    tip_chord = taper * root_chord
    for side, tip_id, root_id in ((-1.0, 3, 4), (1.0, 5, 6)):
        tip_le = np.array([side * half, y_root + half * np.tan(dihedral), root_le_z + half * np.tan(sweep)])
        root_le = np.array([0.0, y_root, root_le_z])
        b.add("wing_left" if side < 0 else "wing_right", lifting_surface(root_le, root_chord, tip_le, tip_chord, tc))
        b.keypoint(tip_id, tip_le + np.array([side * 0.01, 0.0, 0.4 * tip_chord]))
        x_side = fus.side_x(root_le_z, y_root)
        b.keypoint(root_id, (side * x_side, y_root, root_le_z + x_side * np.tan(sweep) - 0.002))
    return {"y_root": y_root, "root_le_z": root_le_z, "root_chord": root_chord, "tip_chord": tip_chord,
            "sweep": sweep, "dihedral": dihedral, "half": half}


def add_engines(s: ParamSampler, b: PartBuilder, fus: Fuselage, wing: dict[str, float]) -> None:
    """0, 2 or 4 nacelles under the wings."""
    count = int(s.choice("engines", ["0", "2", "4"], weights=[0.35, 0.45, 0.2]))
    s.record("engines", count)
    if count == 0:
        return
    rn = s.uniform("engine_radius", 0.28, 0.5) * fus.radius
    length_ratio = s.uniform("engine_length", 0.5, 1.0)
    stations = [0.38] if count == 2 else [0.3, 0.6]
    for side in (-1.0, 1.0):
        for eta in stations:
            x = max(eta * wing["half"], fus.radius + 1.8 * rn)
            frac = x / wing["half"]
            chord = wing["root_chord"] * (1.0 - frac * (1.0 - wing["tip_chord"] / wing["root_chord"]))
            le_z = wing["root_le_z"] + x * np.tan(wing["sweep"])
            y_wing = wing["y_root"] + x * np.tan(wing["dihedral"])
            length = max(length_ratio * chord, 3.0 * rn)
            yc = y_wing - 1.6 * rn
            z0 = le_z - 0.45 * length
            b.add("engine", P.frustum((side * x, yc, z0), (side * x, yc, z0 + length), rn, 0.8 * rn, sections=12))
            b.add("pylon", P.box((0.3 * rn, 1.6 * rn, 0.55 * length), (side * x, yc + 0.9 * rn, z0 + 0.5 * length)))


def add_tail(s: ParamSampler, b: PartBuilder, fus: Fuselage) -> None:
    """Vertical fin (id 9) and tailplane halves (ids 7, 8), conventional or T-tail."""
    span = float(s.params["wing_span"])
    t_tail = s.flag("t_tail", 0.3)
    fin_chord = s.uniform("fin_chord", 0.13, 0.28) * fus.length
    fin_height = s.uniform("fin_height", 0.09, 0.2) * fus.length + fus.radius
    fin_sweep = np.radians(s.uniform("fin_sweep_deg", 15.0, 50.0))
    fin_taper = s.uniform("fin_taper", 0.35, 0.8)
    z_tail = fus.z0 + fus.length
    root_le_z = z_tail - fin_chord - 0.01 * fus.length
    r_fin, y_fin = fus.profile(root_le_z + 0.5 * fin_chord)
    base_y = float(y_fin) + 0.2 * float(r_fin)
    tip_le = np.array([0.0, base_y + fin_height, root_le_z + fin_height * np.tan(fin_sweep)])
    tip_chord = fin_taper * fin_chord
    root_le = np.array([0.0, base_y, root_le_z])
    b.add("fin", lifting_surface(root_le, fin_chord, tip_le, tip_chord, 0.1, vertical=True))
    b.keypoint(9, tip_le + np.array([0.0, 0.01, 0.4 * tip_chord]))

    tail_span = s.uniform("tailplane_span_ratio", 0.25, 0.48) * span
    tail_chord = s.uniform("tailplane_chord", 0.25, 0.45) * tail_span
    tail_sweep = np.radians(s.uniform("tailplane_sweep_deg", 5.0, 40.0))
    tail_taper = s.uniform("tailplane_taper", 0.35, 0.8)
    tail_dihedral = np.radians(s.uniform("tailplane_dihedral_deg", -2.0, 10.0))
    if t_tail:
        chord = min(tail_chord, 0.95 * tip_chord / max(tail_taper, 0.5) + 0.3 * tip_chord)
        le = tip_le + np.array([0.0, -0.004, 0.0])
    else:
        chord = min(tail_chord, 0.45 * fus.length)
        le_z = z_tail - chord - 0.015 * fus.length
        _, y_le = fus.profile(le_z + 0.5 * chord)
        le = np.array([0.0, float(y_le), le_z])
    s.record("tailplane_root_chord", chord)
    half = tail_span / 2.0
    for side, tip_id in ((-1.0, 7), (1.0, 8)):
        tip = le + np.array([side * half, half * np.tan(tail_dihedral), half * np.tan(tail_sweep)])
        b.add("tailplane", lifting_surface(le, chord, tip, tail_taper * chord, 0.1))
        b.keypoint(tip_id, tip + np.array([side * 0.01, 0.0, 0.4 * tail_taper * chord]))


def generate(seed: int) -> ProceduralShape:
    """Generate the airplane of ``seed``."""
    s = ParamSampler(np.random.default_rng(seed))
    b = PartBuilder()
    span = s.uniform("wing_span", 0.25, 0.5)
    length = float(np.clip(s.uniform("length_to_span", 0.6, 1.5) * span, 0.2, 0.6))
    s.record("fuselage_length", length)
    radius = float(np.clip(s.uniform("fuselage_radius_ratio", 0.035, 0.075) * length, 0.01, 0.032))
    s.record("fuselage_radius", radius)
    fus = Fuselage(s, length, radius)
    b.add("fuselage", fus.parts())
    b.keypoint(0, (0.0, float(fus.profile(fus.z0)[1]), fus.z0 - 0.01))
    b.keypoint(2, (0.0, float(fus.profile(fus.z0 + length)[1]), fus.z0 + length + 0.01))
    cockpit_z = fus.z0 + max(0.12 * length, 0.8 * fus.nose_len)
    if s.flag("canopy", 0.35):
        cr, cy = fus.profile(cockpit_z)
        b.add("canopy", P.ellipsoid((0.0, float(cy) + 0.75 * float(cr) * fus.height_ratio, cockpit_z),
                                    (0.55 * radius, 0.6 * radius, 1.6 * radius)))
    b.keypoint(1, fus.top(cockpit_z) + np.array([0.0, 0.02, 0.0]))
    wing = add_wings(s, b, fus)
    add_engines(s, b, fus, wing)
    add_tail(s, b, fus)
    return assemble_shape(CATEGORY, seed, s, b)
