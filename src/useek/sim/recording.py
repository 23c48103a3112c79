"""Simulated depth cameras as recorded frames (:mod:`useek.perception.frames`): whole images
(table, robot, distractors and all), their pinhole intrinsics and ``world_T_camera``; distractor
objects on the table; ``useek sim record`` scenes; and the scene-perception observation of
episodes (``--perception scene``: the scene path instead of the segmentation buffer).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from useek.perception.frames import CameraFrame, Intrinsics
from useek.sim.cameras import Camera, CameraSettings, _matrices, corner_cameras

#: OpenGL camera axes (x right, y up, looking along -z) to OpenCV ones (x right, y down, z forward).
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])
#: Perception modes of episodes: PyBullet's segmentation buffer, or the scene path (no mask).
PERCEPTIONS = ("segmentation", "scene")
#: The least support-plane inlier distance of the simulator's scene path (m).
SIM_PLANE_THRESHOLD = 0.001
#: The episodes' workspace: the table in front of the robot, below the cameras (world frame, m).
WORKSPACE_MIN, WORKSPACE_MAX = (0.15, -0.6, -0.1), (1.0, 0.6, 1.2)


def pinhole_of(view: Sequence[float], proj: Sequence[float], width: int, height: int) -> tuple[Intrinsics, np.ndarray]:
    """The pinhole intrinsics and ``world_T_camera`` (OpenCV axes) of a TinyRenderer camera
    with column-major ``view`` and ``proj`` matrices (pixel ``(u, v)`` samples NDC
    ``x = 2u/w - 1``, ``y = 1 - 2(v + 1)/h``, see :func:`useek.sim.cameras.unproject`)."""
    P = np.asarray(proj, dtype=np.float64).reshape(4, 4).T
    V = np.asarray(view, dtype=np.float64).reshape(4, 4).T
    intrinsics = Intrinsics(width * P[0, 0] / 2.0, height * P[1, 1] / 2.0, width / 2.0, height / 2.0 - 1.0, width, height)
    return intrinsics, np.linalg.inv(V) @ GL_TO_CV


def metric_depth(buffer: np.ndarray, proj: Sequence[float]) -> np.ndarray:
    """Depth along the optical axis (m) of an OpenGL depth buffer (values in [0, 1]); 0 where
    nothing was hit (the far plane)."""
    P = np.asarray(proj, dtype=np.float64).reshape(4, 4).T
    d = np.asarray(buffer, dtype=np.float64)
    z = P[2, 3] / ((2.0 * d - 1.0) + P[2, 2])
    return np.where(d < 1.0 - 1e-7, z, 0.0)


def depth_buffer(depth: np.ndarray, proj: Sequence[float]) -> np.ndarray:
    """The inverse of :func:`metric_depth` (where depth > 0)."""
    P = np.asarray(proj, dtype=np.float64).reshape(4, 4).T
    z = np.asarray(depth, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.where(z > 0, (P[2, 3] / np.where(z > 0, z, 1.0) - P[2, 2] + 1.0) / 2.0, 1.0)


@dataclass
class RenderedView:
    """One simulated camera: its frame and PyBullet's segmentation (body id per pixel, -1 none),
    the ground truth the scene path never reads."""

    frame: CameraFrame
    segmentation: np.ndarray
    view: list[float]
    proj: list[float]


def render_views(
    client, cameras: Sequence[Camera], settings: CameraSettings | None = None, rng: np.random.Generator | None = None,
    rgb: bool = False, mask_body: int | None = None,
) -> list[RenderedView]:
    """Render whole depth images of ``cameras``; the sensor model (``depth_noise`` along each
    ray, ``dropout``) applies to every pixel. ``mask_body``: also store that body's pixels as
    the frame's mask."""
    import pybullet as pb

    s = settings or CameraSettings()
    rng = rng or np.random.default_rng(0)
    out = []
    for i, cam in enumerate(cameras):
        view, proj = _matrices(client, cam, s)
        _, _, color, buffer, seg = client.getCameraImage(s.width, s.height, view, proj, renderer=pb.ER_TINY_RENDERER)
        depth = metric_depth(np.asarray(buffer, dtype=np.float64).reshape(s.height, s.width), proj)
        seg = np.asarray(seg).reshape(s.height, s.width)
        body = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
        intrinsics, world_T_camera = pinhole_of(view, proj, s.width, s.height)
        if s.dropout > 0:
            depth = np.where(rng.random(depth.shape) >= s.dropout, depth, 0.0)
        if s.depth_noise > 0:
            v, u = np.mgrid[0 : s.height, 0 : s.width]
            ray = np.sqrt(((u - intrinsics.cx) / intrinsics.fx) ** 2 + ((v - intrinsics.cy) / intrinsics.fy) ** 2 + 1.0)
            depth = np.where(depth > 0, np.maximum(depth + rng.normal(0.0, s.depth_noise, depth.shape) / ray, 1e-6), 0.0)
        image = np.asarray(color, dtype=np.uint8).reshape(s.height, s.width, 4)[..., :3] if rgb else None
        mask = None if mask_body is None else body == mask_body
        out.append(RenderedView(CameraFrame(f"camera{i}", depth, intrinsics, world_T_camera, image, mask), body, list(view), list(proj)))
    return out


def observe_scene_cloud(
    client, near: Sequence[float], settings: CameraSettings | None, rng: np.random.Generator, n_points: int = 2048, body: int | None = None
) -> np.ndarray:
    """What a method sees with ``--perception scene``: the four corner cameras' whole images cut
    by :func:`useek.perception.segmentation.scene_to_cloud` (workspace box, support plane,
    clusters; the cluster nearest ``near``, where the object was put), reduced to ``n_points`` by
    farthest point sampling; the support plane's inlier distance is ``max(1 mm, 3 x depth_noise)``.
    ``body`` is unused (the scene path reads no segmentation).

    Raises:
        ValueError: the scene path found no object.
    """
    from useek.geometry.sampling import resample_cloud
    from useek.perception.segmentation import SceneSettings, scene_to_cloud

    s = settings or CameraSettings()
    frames = [v.frame for v in render_views(client, corner_cameras(), s, rng)]
    # the support plane's inlier distance follows the sensor model: 1 mm for noise-free depth
    # (the default 4 mm is for real cameras), three standard deviations with noise
    plane = max(SIM_PLANE_THRESHOLD, 3.0 * s.depth_noise)
    cut = scene_to_cloud(frames, SceneSettings(WORKSPACE_MIN, WORKSPACE_MAX, plane_threshold=plane, select="nearest", near=tuple(float(x) for x in near)))
    # the fused float64 points, as the segmentation path gives them (float32 rounding alone
    # changes the IK solutions and the grasp outcomes of some episodes)
    cloud = cut.fused[cut.source]
    return cloud[resample_cloud(cloud, n_points)] if cloud.shape[0] > n_points else cloud


def place_distractors(
    scene, root: Path, categories: Sequence[str], count: int, rng: np.random.Generator, avoid: Sequence[tuple[np.ndarray, float]],
    low: Sequence[float] = (0.3, -0.45), high: Sequence[float] = (0.85, 0.45), gap: float = 0.03, tries: int = 300,
) -> list:
    """Put ``count`` test shapes of ``categories`` upright on the table, turned about z, at
    positions in the box ``low``..``high`` whose bounding circles keep ``gap`` from each other and
    from every ``(centre xy, radius)`` in ``avoid``; each try draws the category, the shape, the
    turn and the position anew. Each is held by a support (it stays where it is put).

    Raises:
        ValueError: no room for them after ``tries`` draws each.
    """
    from useek.geometry.transforms import make_transform
    from useek.sim.scene import lift_for, procedural_vertices
    from useek.sim.tasks import UPRIGHT, yaw

    ids = {c: _test_ids(str(root), c) for c in categories}
    placed, circles = [], [(np.asarray(c, dtype=float)[:2], float(r)) for c, r in avoid]
    for _ in range(count):
        for _ in range(tries):
            category = str(categories[int(rng.integers(len(categories)))])
            model_id = ids[category][int(rng.integers(len(ids[category])))]
            V = procedural_vertices(root, category, model_id)
            R = yaw(rng.uniform(-np.pi, np.pi)) @ UPRIGHT
            W = V @ R.T
            centre_offset = (W.max(axis=0) + W.min(axis=0))[:2] / 2
            radius = float(np.linalg.norm(W[:, :2] - centre_offset, axis=1).max())
            xy = rng.uniform(low, high)
            if all(np.linalg.norm(xy - c) > radius + r + gap for c, r in circles):
                break
        else:
            raise ValueError(f"no room on the table for {count} distractors in {tries} draws")
        position = np.array([*(xy - centre_offset), lift_for(V, R, clearance=0.0)])
        placed.append(scene.add_procedural_object(root, category, model_id, make_transform(R, position)))
        circles.append((xy, radius))
    return placed


@lru_cache(maxsize=16)
def _test_ids(root: str, category: str) -> tuple[str, ...]:
    """The test shapes of a category (read once per process)."""
    from useek.data.keypointnet import load_category

    return tuple(sorted(sh.model_id for sh in load_category(root, category, split="test", semantic_ids=None).shapes))


def footprint(vertices: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, float]:
    """``(centre xy, radius)`` of the bounding circle of ``vertices`` (body frame) at ``pose``."""
    W = np.asarray(vertices) @ pose[:3, :3].T + pose[:3, 3]
    centre = (W.max(axis=0) + W.min(axis=0))[:2] / 2
    return centre, float(np.linalg.norm(W[:, :2] - centre, axis=1).max())


def write_truth(folder: Path, payload: dict) -> Path:
    """The ground truth of a recorded scene (``truth.json``; not part of the frames format)."""
    path = Path(folder) / "truth.json"
    path.write_text(json.dumps(payload, indent=1) + "\n")
    return path


__all__ = [
    "GL_TO_CV", "PERCEPTIONS", "RenderedView", "WORKSPACE_MAX", "WORKSPACE_MIN", "depth_buffer", "footprint", "metric_depth",
    "observe_scene_cloud", "pinhole_of", "place_distractors", "render_views", "write_truth",
]
