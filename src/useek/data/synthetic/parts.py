"""Convex primitive builders for the procedural categories.

Every builder returns one closed, convex :class:`trimesh.Trimesh` (the convex hull of a point
set), in metres. Keeping every piece convex lets a physics engine use the parts directly as
collision shapes; the outer surface of an object is the boolean union of its parts.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

ArrayLike = np.ndarray | Sequence[float] | Sequence[Sequence[float]]


def hull(points: ArrayLike) -> trimesh.Trimesh:
    """Convex hull of ``points`` (M, 3) as a closed, outward-oriented mesh.

    Raises:
        ValueError: fewer than four points, or the points span no volume.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if P.shape[0] < 4:
        raise ValueError(f"a convex part needs at least 4 points, got {P.shape[0]}")
    try:
        qh = ConvexHull(P, qhull_options="Qt")
    except QhullError as err:
        raise ValueError("points span no volume; cannot build a convex part") from err
    faces = qh.simplices.copy()
    tri = P[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", normals, qh.equations[:, :3]) < 0.0
    faces[flip] = faces[flip][:, ::-1]
    used, inverse = np.unique(faces, return_inverse=True)
    return trimesh.Trimesh(P[used], inverse.reshape(-1, 3), process=False)


def box(extents: ArrayLike, center: ArrayLike = (0.0, 0.0, 0.0), rotation: np.ndarray | None = None) -> trimesh.Trimesh:
    """Axis-aligned box of size ``extents`` around ``center``, optionally rotated about it."""
    e = np.asarray(extents, dtype=np.float64) / 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64) * e
    if rotation is not None:
        corners = corners @ np.asarray(rotation, dtype=np.float64).T
    return hull(corners + np.asarray(center, dtype=np.float64))


def orthonormal_frame(direction: ArrayLike, hint: ArrayLike = (0.0, 1.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(u, v)`` perpendicular to ``direction`` and to each other.

    ``u`` is as close as possible to ``hint`` (projected off ``direction``); a hint parallel to
    ``direction`` falls back to another axis.
    """
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    h = np.asarray(hint, dtype=np.float64)
    u = h - d * float(h @ d)
    if np.linalg.norm(u) < 1e-6:
        for axis in np.eye(3):
            u = axis - d * float(axis @ d)
            if np.linalg.norm(u) > 1e-3:
                break
    u = u / np.linalg.norm(u)
    v = np.cross(d, u)
    return u, v


def ellipse_section(
    center: ArrayLike,
    direction: ArrayLike,
    radii: tuple[float, float],
    sections: int = 16,
    hint: ArrayLike = (0.0, 1.0, 0.0),
) -> np.ndarray:
    """Points (sections, 3) of an ellipse around ``center`` in the plane normal to ``direction``.

    ``radii[0]`` lies along the in-plane direction closest to ``hint``, ``radii[1]`` across it.
    """
    u, v = orthonormal_frame(direction, hint)
    t = np.linspace(0.0, 2.0 * np.pi, sections, endpoint=False)
    c = np.asarray(center, dtype=np.float64)
    return c + radii[0] * np.cos(t)[:, None] * u + radii[1] * np.sin(t)[:, None] * v


def frustum(
    p0: ArrayLike,
    p1: ArrayLike,
    r0: float | tuple[float, float],
    r1: float | tuple[float, float],
    sections: int = 16,
    hint: ArrayLike = (0.0, 1.0, 0.0),
) -> trimesh.Trimesh:
    """Convex hull of two (elliptic) discs: radius ``r0`` at ``p0`` and ``r1`` at ``p1``.

    A radius of 0 at one end makes a cone; elliptic radii are ``(along hint, across)``.
    """
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    d = p1 - p0
    rr0 = (r0, r0) if np.isscalar(r0) else tuple(r0)
    rr1 = (r1, r1) if np.isscalar(r1) else tuple(r1)
    pts = []
    for p, rr in ((p0, rr0), (p1, rr1)):
        if max(rr) <= 0.0:
            pts.append(p[None, :])
        else:
            pts.append(ellipse_section(p, d, rr, sections, hint))
    return hull(np.vstack(pts))


def cylinder(p0: ArrayLike, p1: ArrayLike, radius: float, sections: int = 16) -> trimesh.Trimesh:
    """Round cylinder of ``radius`` from ``p0`` to ``p1``."""
    return frustum(p0, p1, radius, radius, sections)


def ellipsoid(center: ArrayLike, radii: ArrayLike, subdivisions: int = 2) -> trimesh.Trimesh:
    """Axis-aligned ellipsoid with semi-axes ``radii`` around ``center``."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    return hull(sphere.vertices * np.asarray(radii, dtype=np.float64) + np.asarray(center, dtype=np.float64))


def extrude(polygon: ArrayLike, z0: float, z1: float, axes: tuple[int, int, int] = (0, 1, 2)) -> trimesh.Trimesh:
    """Prism: the convex hull of a 2D polygon (M, 2) swept from ``z0`` to ``z1``.

    ``axes`` maps (polygon u, polygon v, extrusion) to world axes; ``(0, 1, 2)`` extrudes an
    x-y polygon along z, ``(2, 1, 0)`` a z-y polygon along x.
    """
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    pts = np.zeros((2 * poly.shape[0], 3))
    for k, z in enumerate((z0, z1)):
        block = pts[k * poly.shape[0] : (k + 1) * poly.shape[0]]
        block[:, axes[0]] = poly[:, 0]
        block[:, axes[1]] = poly[:, 1]
        block[:, axes[2]] = z
    return hull(pts)


def ellipse_polygon(center: tuple[float, float], radii: tuple[float, float], sections: int = 32) -> np.ndarray:
    """Points (sections, 2) of an axis-aligned 2D ellipse."""
    t = np.linspace(0.0, 2.0 * np.pi, sections, endpoint=False)
    return np.stack([center[0] + radii[0] * np.cos(t), center[1] + radii[1] * np.sin(t)], axis=1)


def tube_chain(
    centers: ArrayLike,
    radii: ArrayLike | float,
    sections: int = 12,
    hint: ArrayLike = (0.0, 1.0, 0.0),
    overlap: float = 0.15,
) -> list[trimesh.Trimesh]:
    """A bent tube as a chain of convex frusta along the polyline ``centers`` (M, 3).

    ``radii`` is a scalar, (M,) round radii, or (M, 2) elliptic radii ``(along hint, across)``.
    Each segment is stretched by ``overlap`` x its length past both ends so consecutive pieces
    interpenetrate and their union has no cracks at the bends.
    """
    C = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(radii, dtype=np.float64)
    if R.ndim == 0:
        R = np.full((C.shape[0], 2), float(R))
    elif R.ndim == 1:
        R = np.stack([R, R], axis=1)
    pieces = []
    for i in range(C.shape[0] - 1):
        a, b = C[i], C[i + 1]
        d = b - a
        ext = overlap * d if 0 < i else 0.0 * d
        ext_b = overlap * d if i + 1 < C.shape[0] - 1 else 0.0 * d
        pieces.append(frustum(a - ext, b + ext_b, tuple(R[i]), tuple(R[i + 1]), sections, hint))
    return pieces


def ring_wedges(
    r_inner: tuple[float, float],
    r_outer: tuple[float, float],
    y0: float,
    y1: float,
    segments: int = 24,
    overlap: float = 0.08,
) -> list[trimesh.Trimesh]:
    """A ring wall (axis y) from ``y0`` to ``y1`` as ``segments`` convex wedges.

    Radii are ``(at y0, at y1)`` so the wall may taper. Each wedge covers ``2 pi / segments`` plus
    ``overlap`` of that angle on both sides, so neighbours interpenetrate.
    """
    step = 2.0 * np.pi / segments
    pieces = []
    for k in range(segments):
        a0, a1 = (k - overlap) * step, (k + 1 + overlap) * step
        angles = np.linspace(a0, a1, 3)
        pts = []
        for y, ri, ro in ((y0, r_inner[0], r_outer[0]), (y1, r_inner[1], r_outer[1])):
            for a in angles:
                c, s = np.cos(a), np.sin(a)
                pts.append((ro * c, y, ro * s))
            for a in (a0, a1):
                c, s = np.cos(a), np.sin(a)
                pts.append((ri * c, y, ri * s))
        pieces.append(hull(pts))
    return pieces


def rotation_x(angle: float) -> np.ndarray:
    """Rotation matrix about +x by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(angle: float) -> np.ndarray:
    """Rotation matrix about +y by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(angle: float) -> np.ndarray:
    """Rotation matrix about +z by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
