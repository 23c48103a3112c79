"""Pure geometry: rotations, SE(3), normalisation, FPS, kNN, NMS, input validation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from useek import geometry as g


@pytest.fixture()
def cloud() -> np.ndarray:
    rng = np.random.default_rng(3)
    return rng.normal(size=(700, 3)) * np.array([1.0, 0.4, 0.2])


def test_random_rotation_is_proper_and_reproducible():
    for seed in range(20):
        R = g.random_rotation(seed)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1.0)
    assert np.array_equal(g.random_rotation(5), g.random_rotation(5))
    assert not np.allclose(g.random_rotation(5), g.random_rotation(6))


def test_random_rotations_are_haar_uniform():
    # Under the Haar measure the rotation angle has density (1 - cos a) / pi, mean pi/2 + 2/pi,
    # and the image of a fixed vector is uniform on the sphere (mean 0).
    Rs = g.random_rotations(4000, seed=0)
    angles = np.array([g.rotation_angle(R) for R in Rs])
    assert abs(angles.mean() - (np.pi / 2 + 2 / np.pi)) < 0.03
    images = Rs @ np.array([0.0, 0.0, 1.0])
    assert np.abs(images.mean(axis=0)).max() < 0.05


def test_transform_inverse_and_application(cloud):
    T = g.random_transform(1, translation_range=2.0)
    moved = g.apply_transform(T, cloud)
    back = g.apply_transform(g.invert_transform(T), moved)
    assert np.allclose(back, cloud, atol=1e-10)
    frames = np.stack([np.eye(4), T])
    out = g.transform_frames(T, frames)
    assert np.allclose(out[0], T) and np.allclose(out[1], T @ T)


def test_axis_angle_matches_rotation_angle():
    R = g.axis_angle_to_matrix(np.array([1.0, 2.0, 3.0]), 0.7)
    assert np.isclose(g.rotation_angle(R), 0.7)


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((5, 2)), "shape"),
        (np.zeros((0, 3)), "at least"),
        (np.array([[0.0, np.nan, 1.0]]), "NaN"),
        (np.array([[0.0, np.inf, 1.0]]), "NaN or infinite"),
        (np.array([["a", "b", "c"]]), "numeric"),
    ],
)
def test_bad_clouds_are_named(bad, message):
    with pytest.raises(ValueError, match=message):
        g.as_cloud(bad)
    with pytest.raises(ValueError, match=message):
        g.farthest_point_sampling(bad, 1)


def test_bad_transforms_are_refused(cloud):
    with pytest.raises(ValueError, match="4x4"):
        g.apply_transform(np.eye(3), cloud)
    reflection = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="reflection"):
        g.apply_transform(reflection, cloud)
    sheared = np.eye(4)
    sheared[0, 1] = 0.5
    with pytest.raises(ValueError, match="orthonormal"):
        g.apply_transform(sheared, cloud)


def test_unit_sphere_normalisation_is_invariant_and_invertible(cloud):
    normed, norm = g.normalize_unit_sphere(cloud)
    assert np.allclose(normed.mean(0), 0.0, atol=1e-12)
    assert np.isclose(np.linalg.norm(normed, axis=1).max(), 1.0)
    assert np.allclose(norm.invert(normed), cloud)
    T = g.random_transform(2)
    moved_normed, _ = g.normalize_unit_sphere(g.apply_transform(T, cloud))
    assert np.allclose(moved_normed, normed @ T[:3, :3].T, atol=1e-10)
    with pytest.raises(ValueError, match="coincide"):
        g.normalize_unit_sphere(np.ones((10, 3)))


def test_bounding_box_normalisation(cloud):
    normed, norm = g.normalize_bounding_box(cloud * 7.0 + 3.0)
    lo, hi = normed.min(0), normed.max(0)
    assert np.allclose((lo + hi) / 2, 0.0, atol=1e-12)
    assert np.isclose(np.linalg.norm(hi - lo), 1.0)
    assert np.allclose(norm.invert(normed), cloud * 7.0 + 3.0)


def test_fps_is_se3_invariant_and_spread(cloud):
    idx = g.farthest_point_sampling(cloud, 64)
    assert len(set(idx.tolist())) == 64
    for seed in range(10):
        moved = g.apply_transform(g.random_transform(seed), cloud)
        assert np.array_equal(g.farthest_point_sampling(moved, 64), idx)
    # the first sample is the point farthest from the centroid
    assert idx[0] == np.argmax(np.linalg.norm(cloud - cloud.mean(0), axis=1))
    # FPS covers the cloud better than the first 64 points do
    cover_fps = g.nearest_distance(cloud[idx], cloud).max()
    cover_first = g.nearest_distance(cloud[:64], cloud).max()
    assert cover_fps < cover_first


def test_fps_torch_matches_numpy(cloud):
    batch = torch.tensor(np.stack([cloud, cloud[::-1].copy()]), dtype=torch.float64)
    idx = g.farthest_point_sampling_torch(batch, 32)
    assert np.array_equal(idx[0].numpy(), g.farthest_point_sampling(cloud, 32))
    assert np.array_equal(idx[1].numpy(), g.farthest_point_sampling(cloud[::-1].copy(), 32))


def test_fps_refuses_too_many(cloud):
    with pytest.raises(ValueError, match="only 700"):
        g.farthest_point_sampling(cloud, 701)


def test_resample_cloud_up_and_down(cloud):
    down = g.resample_cloud(cloud, 100)
    assert down.shape == (100,) and len(set(down.tolist())) == 100
    up = g.resample_cloud(cloud[:50], 120)
    assert up.shape == (120,) and set(up.tolist()) == set(range(50))


def test_knn_is_se3_invariant(cloud):
    idx, dist = g.knn(cloud, 8)
    assert np.array_equal(idx[:, 0], np.arange(len(cloud)))
    assert np.all(np.diff(dist, axis=1) >= 0)
    moved = g.apply_transform(g.random_transform(4), cloud)
    idx2, dist2 = g.knn(moved, 8)
    assert np.array_equal(idx, idx2)
    assert np.allclose(dist, dist2)
    radius_sets = g.radius_neighbors(cloud, 0.3)
    radius_sets2 = g.radius_neighbors(moved, 0.3)
    assert all(np.array_equal(a, b) for a, b in zip(radius_sets, radius_sets2))


def test_greedy_channel_nms_suppresses_and_fills():
    points = np.array([[0, 0, 0], [0.01, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=float)
    scores = np.array(
        [
            [0.9, 0.8, 0.1],  # best for channels 0 and 1
            [0.1, 0.85, 0.1],  # next to point 0: suppressed once 0 is taken
            [0.1, 0.5, 0.2],
            [0.1, 0.1, 0.3],
        ]
    )
    chosen = g.greedy_channel_nms(points, scores, radius=0.1)
    assert chosen.tolist() == [0, 2, 3]
    # without suppression channel 1 takes its own argmax
    assert g.greedy_channel_nms(points, scores, radius=0.0).tolist() == [0, 1, 3]
    # a channel emptied by suppression takes its own argmax
    chosen = g.greedy_channel_nms(points[:2], scores[:2], radius=0.5)
    assert chosen.tolist() == [0, 1, 0]  # channel 2 ties: lowest index


def test_point_nms():
    points = np.array([[0, 0, 0], [0.05, 0, 0], [1, 0, 0]], dtype=float)
    kept = g.point_nms(points, np.array([0.5, 0.9, 0.1]), radius=0.1)
    assert kept.tolist() == [1, 2]


def test_fps_backends_agree(cloud):
    from useek.geometry import sampling

    first = int(np.argmax(np.linalg.norm(cloud - cloud.mean(0), axis=1)))
    assert np.array_equal(sampling._fps_numpy(cloud, 100, first), g.farthest_point_sampling(cloud, 100))


def test_extend_fps_continues_from_seeds():
    from useek.geometry.sampling import extend_farthest_point_sampling, farthest_point_sampling

    P = np.random.default_rng(4).normal(size=(200, 3))
    full = farthest_point_sampling(P, 10)
    np.testing.assert_array_equal(extend_farthest_point_sampling(P, full[:3], 10), full)
    np.testing.assert_array_equal(extend_farthest_point_sampling(P, np.zeros(0, dtype=int), 10), full)
    out = extend_farthest_point_sampling(P, [5, 17], 6)
    assert out[:2].tolist() == [5, 17] and len(set(out.tolist())) == 6
    with pytest.raises(ValueError, match="seeds"):
        extend_farthest_point_sampling(P, [5, 500], 6)


def test_rigid_fit_recovers_a_transform_and_survives_wrong_correspondences():
    from useek.geometry import rigid_fit, robust_rigid_fit

    rng = np.random.default_rng(4)
    A = rng.normal(size=(7, 3))
    for seed in range(5):
        T = g.random_transform(seed, translation_range=2.0)
        B = A @ T[:3, :3].T + T[:3, 3]
        assert np.allclose(rigid_fit(A, B), T, atol=1e-9)
        wrong = B.copy()
        wrong[[1, 4]] = wrong[[4, 1]]  # two swapped channels
        wrong[6] += 3.0  # and one far off
        fit, inliers = robust_rigid_fit(A, wrong, inlier_distance=0.05)
        assert np.allclose(fit, T, atol=1e-9) and inliers.tolist() == [True, False, True, True, False, True, False]
    mirrored = A * [1.0, 1.0, -1.0]
    assert np.isclose(np.linalg.det(rigid_fit(A, mirrored)[:3, :3]), 1.0)  # never a reflection
    with pytest.raises(ValueError, match="at least 3"):
        rigid_fit(A[:2], A[:2])
    with pytest.raises(ValueError, match="NaN"):
        rigid_fit(np.full((3, 3), np.nan), A[:3])
    with pytest.raises(ValueError, match="same shape"):
        rigid_fit(A, A[:4])


def test_knn_indices_equals_the_brute_force_top_k():
    """The KD-tree path gives exactly the top-k lists of the distance matrix; near-ties (here
    duplicated points) and float32 take the brute force itself."""
    from useek.geometry import neighbors
    from useek.geometry.neighbors import knn_indices, smallest, square_distances

    rng = np.random.default_rng(0)
    P = torch.from_numpy(rng.normal(size=(2, 1500, 3)) * [1.0, 0.5, 0.2])
    Q = P[:, ::7].contiguous()
    assert Q.shape[1] * P.shape[1] > neighbors.KNN_TREE_MIN_PAIRS
    for k in (1, 4, 33):
        expect = smallest(square_distances(Q, P), k).indices
        assert neighbors._knn_tree(Q.numpy(), P.numpy(), k) is not None  # no near-tie here: the tree decides
        assert torch.equal(knn_indices(Q, P, k), expect)
        assert torch.equal(knn_indices(P, Q, k), smallest(square_distances(P, Q), k).indices)
    rows = square_distances(Q, P)
    assert torch.equal(knn_indices(Q, P, 8, rows), smallest(rows, 8).indices)
    assert knn_indices(Q[:, :5], Q[:, :5], 9).shape == (2, 5, 5)  # k clamped to the sources
    dup = P.clone()
    dup[:, 1] = dup[:, 0]  # an exact tie: the tree gives up, the top-k decides
    assert neighbors._knn_tree(dup.numpy(), dup.numpy(), 4) is None
    assert torch.equal(knn_indices(dup, dup, 4), smallest(square_distances(dup, dup), 4).indices)
    P32 = P.float()
    assert torch.equal(knn_indices(Q.float(), P32, 4), smallest(square_distances(Q.float(), P32), 4).indices)


def test_fps_rows_are_the_squared_distances_of_the_samples():
    from useek.geometry.sampling import farthest_point_sampling_rows

    P = torch.from_numpy(np.random.default_rng(3).normal(size=(2, 300, 3)))
    idx, rows = farthest_point_sampling_rows(P, 40)
    assert torch.equal(idx, g.farthest_point_sampling_torch(P.float(), 40))  # FPS runs in float64 either way
    expect = ((P[:, None] - P[torch.arange(2)[:, None], idx][:, :, None]) ** 2).sum(-1)
    assert torch.allclose(rows, expect, atol=1e-12)


def test_knn_to_centres_equals_the_brute_force_top_k():
    """k nearest FPS centres of every point, from the centres' own lists, as the top-k says."""
    from useek.geometry import neighbors
    from useek.geometry.neighbors import knn_indices, knn_to_centres, smallest, square_distances
    from useek.geometry.sampling import farthest_point_sampling_rows

    rng = np.random.default_rng(1)
    P = torch.from_numpy(rng.normal(size=(2, 1200, 3)) * [1.0, 0.5, 0.2])
    idx, rows = farthest_point_sampling_rows(P, 200)
    C = torch.stack([P[b, idx[b]] for b in range(2)])
    down = knn_indices(C, P, 20, rows)
    expect = smallest(square_distances(P, C), 4).indices
    assert neighbors._knn_to_centres_np(P.numpy(), C.numpy(), rows.numpy(), down.numpy(), 4, None) is not None
    assert torch.equal(knn_to_centres(P, C, rows, down, 4), expect)
    assert torch.equal(knn_to_centres(P, C, rows, down, 4, knn_indices(C, C, 17)), expect)
    assert torch.equal(knn_to_centres(P, C, rows, down[..., :2], 4), expect)  # few points anchored: KD-tree
    # more neighbours than the default candidate count (the SPRIN-sized student's 33)
    assert torch.equal(knn_to_centres(P, C, rows, down, 33), smallest(square_distances(P, C), 33).indices)
    grid = np.stack(np.meshgrid(np.arange(12.0), np.arange(12.0), np.arange(8.0), indexing="ij"), -1).reshape(1, -1, 3)
    L = torch.from_numpy(grid / 12.0)  # a lattice: exact ties everywhere
    i2, r2 = farthest_point_sampling_rows(L, 200)
    C2 = L[0, i2[0]][None]
    down2 = knn_indices(C2, L, 20, r2)
    assert neighbors._knn_to_centres_np(L.numpy(), C2.numpy(), r2.numpy(), down2.numpy(), 4, None) is None
    assert torch.equal(knn_to_centres(L, C2, r2, down2, 4), smallest(square_distances(L, C2), 4).indices)
