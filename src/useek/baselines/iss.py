"""Intrinsic Shape Signatures (ISS) baseline through Open3D, reduced to K points by FPS."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.data.categories import get_category
from useek.evaluation.registry import register_method
from useek.geometry.neighbors import knn
from useek.geometry.sampling import extend_farthest_point_sampling, farthest_point_sampling
from useek.geometry.validation import as_cloud


def cloud_resolution(points: np.ndarray) -> float:
    """Median distance from each point to its nearest other point."""
    _, dist = knn(points, 2)
    return float(np.median(dist[:, 1]))


def iss_keypoint_indices(
    points: np.ndarray,
    salient_radius: float | None = None,
    non_max_radius: float | None = None,
    gamma_21: float = 0.975,
    gamma_32: float = 0.975,
    min_neighbors: int = 5,
) -> np.ndarray:
    """Indices of the ISS keypoints of a cloud (Open3D's ``compute_iss_keypoints``).

    Radii default to multiples of the cloud resolution (6x salient, 4x non-maximum), the usual
    rule of thumb, so the detector adapts to any scale.
    """
    import open3d as o3d

    P = as_cloud(points, min_points=min_neighbors + 1)
    res = cloud_resolution(P)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    kp = o3d.geometry.keypoint.compute_iss_keypoints(
        pcd,
        salient_radius=salient_radius if salient_radius is not None else 6.0 * res,
        non_max_radius=non_max_radius if non_max_radius is not None else 4.0 * res,
        gamma_21=gamma_21,
        gamma_32=gamma_32,
        min_neighbors=min_neighbors,
    )
    kp_xyz = np.asarray(kp.points)
    if kp_xyz.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    idx, _ = knn(P, 1, kp_xyz)
    return np.unique(idx[:, 0])


@dataclass
class ISSDetector:
    """ISS keypoints reduced (or, if too few, filled up) to ``k`` points by FPS.

    When ISS finds fewer than ``k`` salient points, the remainder is taken by FPS over the whole
    cloud, continuing from the ISS points, so the method always outputs ``k`` keypoints.
    """

    k: int
    name: str = "iss"

    def detect(self, points: np.ndarray) -> np.ndarray:
        P = as_cloud(points, min_points=self.k)
        idx = iss_keypoint_indices(P)
        if idx.size >= self.k:
            chosen = idx[farthest_point_sampling(P[idx], self.k)]
        else:
            chosen = extend_farthest_point_sampling(P, idx, self.k)
        return P[chosen]


@register_method("iss")
def build_iss(category: str, k: int | None = None, **_: object) -> ISSDetector:
    """ISS with ``k`` keypoints (default: the category's detector keypoint count)."""
    return ISSDetector(k=k if k is not None else get_category(category).detector_keypoints)
