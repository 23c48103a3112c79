"""Simulated depth cameras: render depth + segmentation (TinyRenderer), unproject the pixels of
one body, fuse the views into its partial point cloud, with an optional noise/dropout model.

Methods see only this cloud, never the mesh.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from useek.checks import check_fields


@dataclass(frozen=True)
class CameraSettings:
    """Image size, intrinsics and the sensor model.

    Attributes:
        width, height: image size (pixels).
        fov: vertical field of view (degrees).
        near, far: clipping planes (metres).
        depth_noise: standard deviation (metres) of Gaussian noise along each pixel's ray.
        dropout: fraction of object pixels lost at random.
    """

    width: int = 320
    height: int = 240
    fov: float = 50.0
    near: float = 0.05
    far: float = 3.0
    depth_noise: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self)
        if self.width < 8 or self.height < 8:
            raise ValueError(f"camera images must be at least 8x8, got {self.width}x{self.height}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.depth_noise < 0:
            raise ValueError(f"depth_noise must be >= 0, got {self.depth_noise}")


@dataclass(frozen=True)
class Camera:
    """A camera at ``eye`` looking at ``target`` (world z up)."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]


def corner_cameras(target: Sequence[float] = (0.5, 0.0, 0.25), radius: float = 0.9, height: float = 0.55) -> list[Camera]:
    """Four cameras at the table corners around ``target``, looking at it from above."""
    t = np.asarray(target, dtype=np.float64)
    out = []
    for angle in (np.pi / 4, 3 * np.pi / 4, 5 * np.pi / 4, 7 * np.pi / 4):
        eye = t + np.array([radius * np.cos(angle), radius * np.sin(angle), height])
        out.append(Camera(tuple(eye.tolist()), tuple(t.tolist())))
    return out


def fitting_distance(radius: float, fov: float, least: float, fill: float = 0.8) -> float:
    """How far a camera with vertical field of view ``fov`` (degrees) stands from a centre so that
    a sphere of ``radius`` about it fills at most ``fill`` of half the view; at least ``least``."""
    return max(float(least), float(radius) / (fill * np.tan(np.radians(fov) / 2.0)))


def hand_cameras(centre: Sequence[float], distance: float = 0.6, floor: float = 0.03) -> list[Camera]:
    """Four cameras aimed at ``centre`` (where the robot expects the object it holds) from
    ``distance``: at the azimuths of the corner cameras, two looking down from 35 degrees above
    it and two looking up from 15 degrees below, none lower than ``floor`` above the table. A
    held object shows its underside too, which the table hid before the grasp."""
    c = np.asarray(centre, dtype=np.float64)
    out = []
    for i, angle in enumerate((np.pi / 4, 3 * np.pi / 4, 5 * np.pi / 4, 7 * np.pi / 4)):
        elevation = np.radians(35.0 if i % 2 == 0 else -15.0)
        eye = c + distance * np.array([np.cos(elevation) * np.cos(angle), np.cos(elevation) * np.sin(angle), np.sin(elevation)])
        eye[2] = max(eye[2], floor)
        out.append(Camera(tuple(eye.tolist()), tuple(c.tolist())))
    return out


def _matrices(client, camera: Camera, s: CameraSettings) -> tuple[list[float], list[float]]:
    view = client.computeViewMatrix(camera.eye, camera.target, [0, 0, 1])
    proj = client.computeProjectionMatrixFOV(s.fov, s.width / s.height, s.near, s.far)
    return view, proj


def unproject(depth: np.ndarray, mask: np.ndarray, view: Sequence[float], proj: Sequence[float]) -> np.ndarray:
    """World points (M, 3) of the ``mask`` pixels of an OpenGL depth buffer (values in [0, 1])
    rendered with the column-major ``view`` and ``proj`` matrices."""
    h, w = depth.shape
    v, u = np.nonzero(mask)
    # TinyRenderer's pixel (u, v) samples NDC x = 2u/w - 1, y = 1 - 2(v + 1)/h (measured: this
    # puts the points of a rendered box on its faces to 1e-6 m)
    x = 2.0 * u / w - 1.0
    y = 1.0 - 2.0 * (v + 1.0) / h
    z = 2.0 * depth[v, u] - 1.0
    ndc = np.stack([x, y, z, np.ones_like(x)], axis=0)
    clip_to_world = np.linalg.inv(np.asarray(proj, dtype=np.float64).reshape(4, 4).T @ np.asarray(view, dtype=np.float64).reshape(4, 4).T)
    world = clip_to_world @ ndc
    return (world[:3] / world[3]).T


def observe_body(
    client, body: int, cameras: Sequence[Camera], settings: CameraSettings | None = None, rng: np.random.Generator | None = None
) -> np.ndarray:
    """The fused partial cloud (M, 3) of ``body`` seen by ``cameras``.

    Raises:
        ValueError: no camera sees the body.
    """
    import pybullet as pb

    s = settings or CameraSettings()
    rng = rng or np.random.default_rng(0)
    clouds = []
    for cam in cameras:
        view, proj = _matrices(client, cam, s)
        _, _, _, depth, seg = client.getCameraImage(s.width, s.height, view, proj, renderer=pb.ER_TINY_RENDERER)
        depth = np.asarray(depth, dtype=np.float64).reshape(s.height, s.width)
        seg = np.asarray(seg).reshape(s.height, s.width)
        mask = (seg & ((1 << 24) - 1)) == body
        if s.dropout > 0:
            mask &= rng.random(mask.shape) >= s.dropout
        pts = unproject(depth, mask, view, proj)
        if s.depth_noise > 0 and len(pts):
            rays = pts - np.asarray(cam.eye)
            rays /= np.linalg.norm(rays, axis=1, keepdims=True)
            pts = pts + rays * rng.normal(0.0, s.depth_noise, size=(len(pts), 1))
        clouds.append(pts)
    cloud = np.concatenate(clouds) if clouds else np.zeros((0, 3))
    if cloud.shape[0] == 0:
        raise ValueError(f"no camera sees body {body}")
    return cloud


def observe_cloud(client, body: int, settings: CameraSettings | None, rng: np.random.Generator, n_points: int = 2048) -> np.ndarray:
    """What a method sees of ``body``: the four corner cameras' fused cloud, reduced to
    ``n_points`` by farthest point sampling when larger.

    Raises:
        ValueError: no camera sees the body.
    """
    from useek.geometry.sampling import resample_cloud

    cloud = observe_body(client, body, corner_cameras(), settings, rng)
    return cloud[resample_cloud(cloud, n_points)] if cloud.shape[0] > n_points else cloud


def view_directions(count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` unit directions: one random direction, or the corners of a randomly rotated
    tetrahedron (4), or random ones."""
    from useek.geometry.transforms import random_rotation

    if count == 4:
        corners = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=np.float64) / np.sqrt(3.0)
        return corners @ random_rotation(rng).T
    v = rng.normal(size=(count, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def render_mesh_views(vertices: np.ndarray, faces: np.ndarray, directions: np.ndarray, settings: CameraSettings | None = None, rng: np.random.Generator | None = None) -> np.ndarray:
    """The fused cloud of a mesh seen by cameras looking at its centre from ``directions``
    (unit vectors, from the object to the camera) at 2.5 times its radius; mesh units."""
    import pybullet as pb

    from useek.sim.scene import direct_client

    V = np.asarray(vertices, dtype=np.float64)
    centre = (V.max(axis=0) + V.min(axis=0)) / 2
    radius = float(np.linalg.norm(V - centre, axis=1).max())
    s = settings or CameraSettings()
    s = CameraSettings(s.width, s.height, s.fov, max(1e-3, 0.2 * radius), 6.0 * radius, s.depth_noise, s.dropout)
    client = direct_client()
    try:
        visual = client.createVisualShape(pb.GEOM_MESH, vertices=(V - centre).tolist(), indices=np.asarray(faces, dtype=np.int64).reshape(-1).tolist())
        body = client.createMultiBody(0, -1, visual)
        cams = [Camera(tuple((2.5 * radius * d).tolist()), (0.0, 0.0, 0.0)) for d in np.asarray(directions, dtype=np.float64)]
        # a camera looking straight down its up vector is degenerate: nudge those directions
        cams = [c if abs(np.asarray(c.eye)[2]) < 0.999 * 2.5 * radius else Camera((c.eye[0] + 1e-3 * radius, c.eye[1], c.eye[2]), c.target) for c in cams]
        return observe_body(client, body, cams, s, rng) + centre
    finally:
        client.disconnect()


#: The viewpoint of episode pictures: the table seen from the front right.
OVERVIEW = Camera((1.25, -0.75, 0.75), (0.45, 0.0, 0.15))


def render_rgb(client, camera: Camera = OVERVIEW, width: int = 320, height: int = 240) -> np.ndarray:
    """An RGB picture (height, width, 3) uint8 of the scene."""
    import pybullet as pb

    s = CameraSettings(width=width, height=height)
    view, proj = _matrices(client, camera, s)
    _, _, rgb, _, _ = client.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER)
    return np.asarray(rgb, dtype=np.uint8).reshape(height, width, 4)[..., :3]


__all__ = [
    "OVERVIEW",
    "Camera",
    "CameraSettings",
    "corner_cameras",
    "fitting_distance",
    "hand_cameras",
    "observe_body",
    "render_mesh_views",
    "render_rgb",
    "unproject",
    "view_directions",
]
