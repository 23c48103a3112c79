"""Scene cloud to object cloud with no mask: crop to a workspace box, remove the support plane
(RANSAC), cluster what is left (Euclidean clustering of voxel centres: DBSCAN with one
neighbour per core point) and pick the object cluster (the largest, or the one nearest a given
point). Each step's point count and time are reported; where every camera has a mask, the mask
pixels are used instead and nothing is segmented.

Geometry only (pure numpy/scipy); the steps are pose-dependent by nature (a box, a plane).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from useek.perception.frames import CameraFrame

SELECTIONS = ("largest", "nearest")


class SceneError(ValueError):
    """A scene from which no object cloud can be cut (the message says at which step and why)."""


@dataclass(frozen=True)
class SceneSettings:
    """How the object is cut out of a scene. Distances in metres, world frame.

    Attributes:
        box_min, box_max: the workspace box (points outside are dropped).
        support_plane: look for a support plane at all (a held object has none under it, and a
            flat face of its own could pass for one).
        plane_threshold: RANSAC inlier distance of the support plane; points within it, or below
            the plane (away from the cameras), are removed.
        plane_min_fraction: the plane is removed only when it holds at least this fraction of
            the cropped points (else the scene is taken to have no support plane in view).
        plane_iterations, plane_samples: RANSAC hypotheses, and the points they are scored on.
        voxel: voxel side of the clustering (one centre per occupied voxel).
        cluster_distance: voxel centres closer than this are in one cluster.
        min_cluster_points: clusters with fewer points are noise.
        select: ``largest`` or ``nearest`` (the cluster with a point nearest ``near``).
        near: the point for ``select="nearest"``.
        seed: RANSAC seed.
    """

    box_min: tuple[float, float, float] = (0.15, -0.6, -0.1)
    box_max: tuple[float, float, float] = (1.0, 0.6, 1.2)
    support_plane: bool = True
    plane_threshold: float = 0.004
    plane_min_fraction: float = 0.3
    plane_iterations: int = 100
    plane_samples: int = 3000
    voxel: float = 0.006
    cluster_distance: float = 0.012
    min_cluster_points: int = 50
    select: str = "largest"
    near: tuple[float, float, float] | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.box_min, dtype=float), np.asarray(self.box_max, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not (lo < hi).all():
            raise ValueError(f"the workspace box needs box_min < box_max on every axis, got {self.box_min} and {self.box_max}")
        for name in ("plane_threshold", "voxel", "cluster_distance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.select not in SELECTIONS:
            raise ValueError(f"select must be one of {SELECTIONS}, got {self.select!r}")
        if self.select == "nearest" and self.near is None:
            raise ValueError("select='nearest' needs the point 'near'")
        if self.plane_iterations < 1 or self.plane_samples < 3 or self.min_cluster_points < 1:
            raise ValueError("plane_iterations, min_cluster_points must be >= 1 and plane_samples >= 3")


@dataclass
class SceneCloud:
    """The object cloud cut out of a scene, and how it was cut.

    Attributes:
        points: (M, 3) float32 object points (world frame).
        counts: points left after each step (``fused``, ``cropped``, ``off_plane``, ``clustered``,
            ``object``), or ``fused`` and ``object`` when masks were used.
        seconds: time of each step.
        plane: ``(normal, offset)`` of the removed support plane (``normal . x = offset``,
            normal toward the cameras), or None.
        cluster_sizes: point counts of the clusters, largest first.
        source: flat indices of the object points into the fused cloud (for diagnostics).
        fused: the fused cloud's points (for views).
    """

    points: np.ndarray
    counts: dict[str, int] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    plane: tuple[np.ndarray, float] | None = None
    cluster_sizes: list[int] = field(default_factory=list)
    source: np.ndarray | None = None
    fused: np.ndarray | None = None
    used_masks: bool = False

    def report(self) -> dict[str, object]:
        """Counts, timings and the plane as plain JSON values."""
        plane = None if self.plane is None else {"normal": self.plane[0].tolist(), "offset": float(self.plane[1])}
        return {"counts": dict(self.counts), "seconds": dict(self.seconds), "plane": plane, "cluster_sizes": list(self.cluster_sizes), "used_masks": self.used_masks}


def crop_to_box(points: np.ndarray, box_min: Sequence[float], box_max: Sequence[float]) -> np.ndarray:
    """Indices of the points inside the axis-aligned box."""
    P = np.asarray(points)
    return np.flatnonzero(((P >= np.asarray(box_min)) & (P <= np.asarray(box_max))).all(axis=1))


def fit_support_plane(
    points: np.ndarray, threshold: float, iterations: int = 100, samples: int = 3000, seed: int = 0
) -> tuple[np.ndarray, float, float]:
    """The plane with the most points within ``threshold`` (RANSAC over ``iterations`` three-point
    hypotheses scored on ``samples`` seeded points, refined by least squares on its inliers):
    ``(unit normal, offset, inlier fraction of the scored points)``, ``normal . x = offset``."""
    from useek.geometry.cleaning import ransac_plane

    P = np.asarray(points, dtype=np.float64)
    rng = np.random.default_rng(seed)
    S = P[rng.choice(len(P), samples, replace=False)] if len(P) > samples else P
    normal, offset, inliers = ransac_plane(S, threshold, iterations, rng)
    if inliers.sum() >= 3:
        Q = S[inliers]
        centre = Q.mean(axis=0)
        normal = np.linalg.svd(Q - centre, full_matrices=False)[2][2]
        offset = float(normal @ centre)
        inliers = np.abs(S @ normal - offset) <= threshold
    return normal, float(offset), float(inliers.mean())


def euclidean_clusters(points: np.ndarray, voxel: float, distance: float) -> np.ndarray:
    """A cluster label (N,) per point: points are grouped by voxel of side ``voxel``; voxel
    centres closer than ``distance`` are linked; the linked components are the clusters
    (DBSCAN with ``min_samples=1`` on the voxel centres). Labels are 0..C-1, largest first."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    P = np.asarray(points, dtype=np.float64)
    if len(P) == 0:
        return np.zeros(0, dtype=np.int64)
    keys = np.floor((P - P.min(axis=0)) / voxel).astype(np.int64)
    dims = keys.max(axis=0) + 1
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    _, first, inverse = np.unique(flat, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse)
    centres = np.stack([np.bincount(inverse, weights=P[:, j]) for j in range(3)], axis=1) / counts[:, None]
    pairs = cKDTree(centres).query_pairs(distance, output_type="ndarray")
    n = len(centres)
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else coo_matrix((n, n), dtype=np.int8)
    _, voxel_label = connected_components(graph, directed=False)
    label = voxel_label[inverse]
    sizes = np.bincount(label)
    order = np.argsort(-sizes, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[label]


#: A point filter: ``(N, 3)`` world points -> boolean mask (N,) of the points to drop (the robot's).
PointFilter = Callable[[np.ndarray], np.ndarray]


def scene_to_cloud(
    frames: Sequence[CameraFrame], settings: SceneSettings | None = None, use_masks: bool = True, exclude: PointFilter | None = None
) -> SceneCloud:
    """The object's cloud from a scene's frames (see the module docstring). With ``use_masks``
    and a mask on every camera, the mask pixels are the object and nothing is segmented.
    ``exclude`` (optional, e.g. the robot self-filter of :mod:`useek.perception.self_filter`)
    drops points right after the crop (after fusion with masks); ``counts["off_robot"]`` says
    how many are left.

    Raises:
        SceneError: nothing measured, an empty crop, or no cluster left once the support plane
            is removed (the scene's only cluster is the table).
    """
    from useek.perception.fusion import fuse_frames

    s = settings or SceneSettings()
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    masked = use_masks and bool(frames) and all(f.mask is not None for f in frames)
    fused = fuse_frames(frames, use_masks=masked)
    seconds["fuse"] = time.perf_counter() - start
    counts = {"fused": len(fused.points)}
    if counts["fused"] == 0:
        raise SceneError("no camera measured any depth" + (" inside its mask" if masked else "") + f" ({len(frames)} cameras)")
    if masked:
        source = np.arange(counts["fused"])
        if exclude is not None:
            t = time.perf_counter()
            source = source[~np.asarray(exclude(fused.points), dtype=bool)]
            seconds["self_filter"] = time.perf_counter() - t
            counts["off_robot"] = len(source)
            if len(source) == 0:
                raise SceneError(f"every one of the {counts['fused']} masked points lies on the robot")
        seconds["total"] = time.perf_counter() - start
        return SceneCloud(fused.points[source].astype(np.float32), {**counts, "object": len(source)}, seconds, source=source, fused=fused.points, used_masks=True)

    t = time.perf_counter()
    idx = crop_to_box(fused.points, s.box_min, s.box_max)
    seconds["crop"] = time.perf_counter() - t
    counts["cropped"] = len(idx)
    if len(idx) == 0:
        raise SceneError(f"the workspace box {list(s.box_min)} .. {list(s.box_max)} holds none of the {counts['fused']} fused points: check the box and world_T_camera")
    if exclude is not None:
        t = time.perf_counter()
        idx = idx[~np.asarray(exclude(fused.points[idx]), dtype=bool)]
        seconds["self_filter"] = time.perf_counter() - t
        counts["off_robot"] = len(idx)
        if len(idx) == 0:
            raise SceneError(f"every one of the {counts['cropped']} cropped points lies on the robot")
    P = fused.points[idx]

    t = time.perf_counter()
    plane = None
    if s.support_plane and len(P) >= 3:
        normal, offset, fraction = fit_support_plane(P, s.plane_threshold, s.plane_iterations, s.plane_samples, s.seed)
        if fraction >= s.plane_min_fraction:
            eyes = np.stack([f.world_T_camera[:3, 3] for f in frames])
            if (eyes @ normal - offset).mean() < 0:  # the normal points toward the cameras
                normal, offset = -normal, -offset
            keep = P @ normal - offset > s.plane_threshold
            idx, P = idx[keep], P[keep]
            plane = (normal, offset)
    seconds["plane"] = time.perf_counter() - t
    counts["off_plane"] = len(idx)

    t = time.perf_counter()
    labels = euclidean_clusters(P, s.voxel, s.cluster_distance)
    sizes = np.bincount(labels) if len(labels) else np.zeros(0, dtype=np.int64)
    real = np.flatnonzero(sizes >= s.min_cluster_points)
    seconds["cluster"] = time.perf_counter() - t
    counts["clustered"] = int(sizes[real].sum())
    if len(real) == 0:
        where = "the support plane" if plane is not None else "the crop"
        raise SceneError(
            f"no object: once {where} is removed, {len(P)} points are left and no cluster holds {s.min_cluster_points} of them "
            "(the scene's only cluster is the table, or the box misses the object)"
        )

    t = time.perf_counter()
    if s.select == "largest":
        chosen = int(real[0])
    else:
        dist = np.full(len(sizes), np.inf)
        np.minimum.at(dist, labels, np.linalg.norm(P - np.asarray(s.near, dtype=np.float64), axis=1))
        chosen = int(real[int(np.argmin(dist[real]))])
    pick = labels == chosen
    seconds["select"] = time.perf_counter() - t
    counts["object"] = int(pick.sum())
    seconds["total"] = time.perf_counter() - start
    return SceneCloud(P[pick].astype(np.float32), counts, seconds, plane, [int(v) for v in sizes[real]], idx[pick], fused.points)


__all__ = ["SELECTIONS", "PointFilter", "SceneCloud", "SceneError", "SceneSettings", "crop_to_box", "euclidean_clusters", "fit_support_plane", "scene_to_cloud"]
