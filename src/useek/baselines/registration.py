"""Global + local rigid registration: a seeded RANSAC on FPFH feature matches, then ICP.

Used by the "Skeleton Merger w/ ICP" keypoint baseline (register a moved cloud to a canonical
training template, run the teacher there, map the keypoints back) and by the ICP manipulation
baseline. Both clouds are brought to a common unit-sphere frame first, so the voxel size and
radii below are fractions of the object size and do not depend on its units.

Open3D computes the downsampled clouds, their normals and FPFH features, and refines the pose
with point-to-point ICP. The global stage is our own RANSAC loop in numpy, drawn from
``np.random.default_rng(seed)``: Open3D's ``registration_ransac_based_on_feature_matching``
does not repeat run to run even when seeded (isl-org/Open3D#7475). Every step here is
deterministic, so the same clouds and settings give the same transform bit for bit.

The loop: every source point is matched to its ``feature_neighbors`` nearest target points in
FPFH space (2 by default: on 20 procedural airplanes and 20 knives, one transform seed, that
registered more clouds than 1 or 3 neighbours or matches in both directions, and on the first 10
of each more than mutual nearest neighbours; benchmarks/registration_ransac.py compares the
result with Open3D's RANSAC). Each hypothesis is a Kabsch fit on 3 sampled
correspondences, kept only if the three edge lengths agree between the clouds (ratio at least
``edge_ratio``) and the three fitted points land within the RANSAC distance of their partners.
Kept hypotheses are ranked by how many correspondences they explain; the best few of every
batch are scored by their fitness on the downsampled clouds (fraction of source points with a
target point within the RANSAC distance, ties to the lower RMS distance), and the best fitness
seeds ICP. The loop stops after ``ransac_iterations`` hypotheses, or once ``confidence`` says
an all-inlier sample has been drawn at the best inlier fraction seen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.checks import check_fields
from useek.geometry.normalization import normalize_unit_sphere
from useek.geometry.transforms import make_transform
from useek.geometry.validation import as_cloud


@dataclass(frozen=True)
class RegistrationSettings:
    """Registration parameters, in unit-sphere units.

    Attributes:
        voxel: voxel size of the downsampled clouds the features are computed on.
        normal_radius, feature_radius: neighbourhood radii of normals and FPFH, in voxels.
        ransac_distance, icp_distance: inlier distances of RANSAC and ICP, in voxels.
        ransac_iterations: most RANSAC hypotheses drawn; ``confidence`` its early-stop confidence.
        seed: seed of the RANSAC sampler (``np.random.default_rng(seed)``).
        edge_ratio: least ratio between matching edge lengths of a sampled triplet.
        batch: hypotheses drawn per vectorised batch.
        candidates: hypotheses per batch (the most correspondence inliers) whose fitness on the
            downsampled clouds is evaluated.
        feature_neighbors: target points each source point is matched to (nearest in FPFH).
    """

    voxel: float = 0.05
    normal_radius: float = 2.0
    feature_radius: float = 5.0
    ransac_distance: float = 1.5
    icp_distance: float = 1.0
    ransac_iterations: int = 100_000
    confidence: float = 0.999
    seed: int = 0
    edge_ratio: float = 0.9
    batch: int = 1000
    candidates: int = 8
    feature_neighbors: int = 2

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class RegistrationResult:
    """``transform`` (4x4) maps source points onto the target; ``fitness`` is the fraction of
    source points with a target point within the ICP distance, ``rmse`` their RMS distance
    (both in the target's units)."""

    transform: np.ndarray
    fitness: float
    rmse: float


def _features(points: np.ndarray, s: RegistrationSettings) -> tuple[np.ndarray, np.ndarray]:
    """Downsampled points (n, 3) and their FPFH features (n, 33), computed by Open3D."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    down = pcd.voxel_down_sample(s.voxel)
    down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=s.normal_radius * s.voxel, max_nn=30))
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(
        down, o3d.geometry.KDTreeSearchParamHybrid(radius=s.feature_radius * s.voxel, max_nn=100)
    )
    return np.asarray(down.points, dtype=np.float64), np.asarray(fpfh.data, dtype=np.float64).T


def feature_correspondences(source_features: np.ndarray, target_features: np.ndarray, neighbors: int = 2) -> np.ndarray:
    """Index pairs ``(i, j)`` (C, 2): each source point ``i`` with its ``neighbors`` nearest
    target points ``j`` in feature space (fewer where the target has fewer points)."""
    from scipy.spatial import cKDTree

    k = max(1, min(int(neighbors), len(target_features)))
    nearest = cKDTree(target_features).query(source_features, k=k)[1].reshape(len(source_features), k)
    src = np.repeat(np.arange(len(source_features)), k)
    return np.stack([src, nearest.ravel()], axis=1)


def _kabsch_batch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotations (B, 3, 3) and translations (B, 3) with ``R a_k + t ~ b_k`` for
    point sets a, b of shape (B, n, 3)."""
    ca, cb = a.mean(axis=1), b.mean(axis=1)
    H = np.einsum("bki,bkj->bij", a - ca[:, None], b - cb[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("bij,bjk->bik", U, Vt)))
    d[d == 0] = 1.0
    D = np.zeros_like(H)
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.einsum("bji,bjk,bkl->bil", Vt, D, U.transpose(0, 2, 1))  # V D U^T
    t = cb - np.einsum("bij,bj->bi", R, ca)
    return R, t


def _fitness(tree, source: np.ndarray, R: np.ndarray, t: np.ndarray, distance: float) -> tuple[float, float]:
    """Fraction of ``source`` points moved by (R, t) with a point of ``tree`` within ``distance``,
    and their RMS distance (inf when there is none)."""
    d = tree.query(source @ R.T + t, k=1, distance_upper_bound=distance)[0]
    inlier = np.isfinite(d)
    n = int(inlier.sum())
    return n / len(source), float(np.sqrt(np.square(d[inlier]).sum() / n)) if n else float("inf")


def seeded_ransac(
    source: np.ndarray,
    target: np.ndarray,
    correspondences: np.ndarray,
    distance: float,
    settings: RegistrationSettings,
) -> np.ndarray:
    """The global pose (4x4) of ``source`` onto ``target`` from candidate correspondences
    ``(i, j)`` (see the module docstring); the identity when no hypothesis passes the checks."""
    from scipy.spatial import cKDTree

    s = settings
    rng = np.random.default_rng(s.seed)
    best_T = np.eye(4)
    C = len(correspondences)
    if C < 3:
        return best_T
    a_all, b_all = source[correspondences[:, 0]], target[correspondences[:, 1]]
    tree = cKDTree(target)
    best_key = (-1.0, 0.0)  # (fitness, -rmse): the larger, the better
    best_inliers = 0
    needed = s.ransac_iterations
    drawn = 0
    pairs = ((0, 1), (1, 2), (0, 2))
    while drawn < min(needed, s.ransac_iterations):
        size = min(s.batch, s.ransac_iterations - drawn)
        drawn += size
        idx = rng.integers(0, C, size=(size, 3))
        ok = (idx[:, 0] != idx[:, 1]) & (idx[:, 1] != idx[:, 2]) & (idx[:, 0] != idx[:, 2])
        a, b = a_all[idx], b_all[idx]
        for i, j in pairs:
            ls = np.linalg.norm(a[:, i] - a[:, j], axis=1)
            lt = np.linalg.norm(b[:, i] - b[:, j], axis=1)
            ok &= (ls >= s.edge_ratio * lt) & (lt >= s.edge_ratio * ls)
        if not ok.any():
            continue
        idx, a, b = idx[ok], a[ok], b[ok]
        R, t = _kabsch_batch(a, b)
        close = np.linalg.norm(np.einsum("bij,bkj->bki", R, a) + t[:, None] - b, axis=2) <= distance
        ok = close.all(axis=1)
        if not ok.any():
            continue
        R, t = R[ok], t[ok]
        moved = np.einsum("bij,cj->bci", R, a_all) + t[:, None]
        counts = (np.linalg.norm(moved - b_all, axis=2) <= distance).sum(axis=1)
        order = np.argsort(-counts, kind="stable")[: s.candidates]
        for k in order:
            fit, rmse = _fitness(tree, source, R[k], t[k], distance)
            if (fit, -rmse) > best_key:
                best_key = (fit, -rmse)
                best_T = make_transform(R[k], t[k])
        if counts[order[0]] > best_inliers:
            best_inliers = int(counts[order[0]])
            w = best_inliers / C
            needed = drawn if w >= 1.0 else int(np.ceil(np.log(1.0 - s.confidence) / np.log(1.0 - w**3)))
    return best_T


def register(source: np.ndarray, target: np.ndarray, settings: RegistrationSettings | None = None) -> RegistrationResult:
    """Rigid transform taking ``source`` (N, 3) onto ``target`` (M, 3): a seeded RANSAC on FPFH
    correspondences for the global pose, refined by point-to-point ICP. Deterministic: the
    same inputs and settings give the same result.

    Raises:
        ValueError: a cloud is malformed or has fewer than 8 points.
    """
    import open3d as o3d
    from scipy.spatial import cKDTree

    s = settings or RegistrationSettings()
    src_raw = as_cloud(source, min_points=8, name="source")
    tgt_raw = as_cloud(target, min_points=8, name="target")
    src, src_norm = normalize_unit_sphere(src_raw)
    tgt, tgt_norm = normalize_unit_sphere(tgt_raw)
    src = np.asarray(src, dtype=np.float64)
    tgt = np.asarray(tgt, dtype=np.float64)
    src_down, src_f = _features(src, s)
    tgt_down, tgt_f = _features(tgt, s)
    pairs = feature_correspondences(src_f, tgt_f, s.feature_neighbors)
    coarse = seeded_ransac(src_down, tgt_down, pairs, s.ransac_distance * s.voxel, s)
    reg = o3d.pipelines.registration
    src_pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    tgt_pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt))
    fine = reg.registration_icp(src_pcd, tgt_pcd, s.icp_distance * s.voxel, coarse, reg.TransformationEstimationPointToPoint())
    T_norm = np.asarray(fine.transformation, dtype=np.float64)
    R, tau = T_norm[:3, :3], T_norm[:3, 3]
    # fitness and RMS distance computed here: Open3D's parallel sums vary in the last digits
    fitness, rmse = _fitness(cKDTree(tgt), src, R, tau, s.icp_distance * s.voxel)
    # unit frames: u = (p - c) / a. The registration maps u_s to R u_s + tau; as a rigid map of
    # raw points (object sizes may differ, so no scale) it keeps R and sends the source centroid
    # to the target point c_t + a_t tau
    t = tgt_norm.center + tgt_norm.scale * tau - R @ src_norm.center
    return RegistrationResult(make_transform(R, t), float(fitness), float(rmse) * tgt_norm.scale if fitness else 0.0)


__all__ = ["RegistrationResult", "RegistrationSettings", "feature_correspondences", "register", "seeded_ransac"]
