"""Global + local rigid registration with Open3D: RANSAC on FPFH feature matches, then ICP.

Used by the "Skeleton Merger w/ ICP" keypoint baseline (register a moved cloud to a canonical
training template, run the teacher there, map the keypoints back) and by the ICP manipulation
baseline. Both clouds are brought to a common unit-sphere frame first, so the voxel size and
radii below are fractions of the object size and do not depend on its units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.geometry.normalization import normalize_unit_sphere
from useek.geometry.transforms import make_transform
from useek.geometry.validation import as_cloud


@dataclass(frozen=True)
class RegistrationSettings:
    """Open3D registration parameters, in unit-sphere units.

    Attributes:
        voxel: voxel size of the downsampled clouds the features are computed on.
        normal_radius, feature_radius: neighbourhood radii of normals and FPFH, in voxels.
        ransac_distance, icp_distance: inlier distances of RANSAC and ICP, in voxels.
        ransac_iterations: RANSAC iterations; ``confidence`` its early-stop confidence.
        seed: seed of Open3D's random generator (RANSAC is randomised).
    """

    voxel: float = 0.05
    normal_radius: float = 2.0
    feature_radius: float = 5.0
    ransac_distance: float = 1.5
    icp_distance: float = 1.0
    ransac_iterations: int = 100_000
    confidence: float = 0.999
    seed: int = 0


@dataclass(frozen=True)
class RegistrationResult:
    """``transform`` (4x4) maps source points onto the target; ``fitness`` is the fraction of
    source points with a target point within the ICP distance, ``rmse`` their RMS distance
    (both in the target's units)."""

    transform: np.ndarray
    fitness: float
    rmse: float


def _features(points: np.ndarray, s: RegistrationSettings):
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    down = pcd.voxel_down_sample(s.voxel)
    down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=s.normal_radius * s.voxel, max_nn=30))
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(
        down, o3d.geometry.KDTreeSearchParamHybrid(radius=s.feature_radius * s.voxel, max_nn=100)
    )
    return down, fpfh


def register(source: np.ndarray, target: np.ndarray, settings: RegistrationSettings | None = None) -> RegistrationResult:
    """Rigid transform taking ``source`` (N, 3) onto ``target`` (M, 3): RANSAC on FPFH
    correspondences for the global pose, refined by point-to-point ICP.

    Open3D's RANSAC is seeded but not reproducible run to run (upstream issue
    isl-org/Open3D#7475), so results of this baseline can differ slightly between runs.

    Raises:
        ValueError: a cloud is malformed or has fewer than 8 points.
    """
    import open3d as o3d

    s = settings or RegistrationSettings()
    src_raw = as_cloud(source, min_points=8, name="source")
    tgt_raw = as_cloud(target, min_points=8, name="target")
    src, src_norm = normalize_unit_sphere(src_raw)
    tgt, tgt_norm = normalize_unit_sphere(tgt_raw)
    reg = o3d.pipelines.registration
    o3d.utility.random.seed(int(s.seed))
    src_down, src_f = _features(src, s)
    tgt_down, tgt_f = _features(tgt, s)
    coarse = reg.registration_ransac_based_on_feature_matching(
        src_down,
        tgt_down,
        src_f,
        tgt_f,
        True,
        s.ransac_distance * s.voxel,
        reg.TransformationEstimationPointToPoint(False),
        3,
        [
            reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
            reg.CorrespondenceCheckerBasedOnDistance(s.ransac_distance * s.voxel),
        ],
        reg.RANSACConvergenceCriteria(s.ransac_iterations, s.confidence),
    )
    src_pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    tgt_pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt))
    fine = reg.registration_icp(
        src_pcd, tgt_pcd, s.icp_distance * s.voxel, np.asarray(coarse.transformation), reg.TransformationEstimationPointToPoint()
    )
    T_norm = np.asarray(fine.transformation, dtype=np.float64)
    # unit frames: u = (p - c) / a. The registration maps u_s to R u_s + tau; as a rigid map of
    # raw points (object sizes may differ, so no scale) it keeps R and sends the source centroid
    # to the target point c_t + a_t tau
    R, tau = T_norm[:3, :3], T_norm[:3, 3]
    t = tgt_norm.center + tgt_norm.scale * tau - R @ src_norm.center
    return RegistrationResult(make_transform(R, t), float(fine.fitness), float(fine.inlier_rmse) * tgt_norm.scale)


__all__ = ["RegistrationResult", "RegistrationSettings", "register"]
