"""The student network (useek.models.invariant): exact SE(3) invariance, determinism, degenerate
clouds, batching, precomputed indices, configs, and that a tiny one learns."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from useek.geometry.sampling import farthest_point_sampling_torch
from useek.geometry.neighbors import gather
from useek.models.invariant import (
    ForwardGeometry,
    InvariantConvConfig,
    InvariantIndices,
    InvariantLevelConfig,
    InvariantNet,
    InvariantNetConfig,
    InvariantUpConfig,
    _fps_torch,
    compute_invariant_indices,
    farthest_point_sampling_rows,
    neighbor_weights,
    normalize_clouds,
    pair_invariants,
)

# ----------------------------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------------------------


def random_rotations(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` uniform random proper rotations (QR of Gaussian matrices, sign-fixed)."""
    out = []
    for _ in range(n):
        q, r = np.linalg.qr(rng.standard_normal((3, 3)))
        q = q * np.sign(np.diag(r))
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]
        out.append(q)
    return np.stack(out)


def posed_copies(cloud: np.ndarray, n: int, seed: int, dtype=np.float32) -> np.ndarray:
    """``n`` copies of ``cloud`` (N, 3) under random rotations, translations in a unit cube and
    scales in [0.5, 2] (the pose is applied in float64, then cast)."""
    rng = np.random.default_rng(seed)
    R = random_rotations(n, rng)
    t = rng.uniform(-0.5, 0.5, (n, 1, 3))
    s = rng.uniform(0.5, 2.0, (n, 1, 1))
    return (s * np.einsum("bij,nj->bni", R, cloud.astype(np.float64)) + t).astype(dtype)


def random_cloud(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((n, 3)) * [1.0, 0.5, 0.25]).astype(np.float32)


def bumpy_box(n: int, seed: int) -> np.ndarray:
    """Surface of an elongated box (2 x 0.6 x 0.3) with two bumps of different sizes."""
    rng = np.random.default_rng(seed)
    half = np.array([1.0, 0.3, 0.15])
    pts = rng.uniform(-1, 1, (n, 3)) * half
    axis = rng.integers(0, 3, n)
    sign = rng.choice([-1.0, 1.0], n)
    pts[np.arange(n), axis] = sign * half[axis]
    for centre, radius, height in (([0.6, 0.0, 0.15], 0.15, 0.2), ([-0.5, 0.1, 0.15], 0.08, 0.1)):
        d = np.linalg.norm(pts[:, :2] - np.array(centre[:2]), axis=1)
        top = np.isclose(pts[:, 2], 0.15)
        pts[:, 2] += np.where(top & (d < radius), height * (1 - (d / radius) ** 2), 0.0)
    return pts.astype(np.float32)


def with_centroid_point(cloud: np.ndarray) -> np.ndarray:
    """Replace the last point so that the centroid lies exactly on it (up to rounding)."""
    P = cloud.astype(np.float64)
    P[:-1] -= P[:-1].mean(0)
    P[-1] = 0.0
    return P.astype(np.float32)


def with_duplicates(cloud: np.ndarray, count: int) -> np.ndarray:
    P = cloud.copy()
    P[-count:] = P[:count]
    return P


@pytest.fixture(scope="module")
def net() -> InvariantNet:
    torch.manual_seed(0)
    return InvariantNet(InvariantNetConfig(num_keypoints=6)).eval()


# ----------------------------------------------------------------------------------------------
# Shapes and configs
# ----------------------------------------------------------------------------------------------


def test_output_and_encode_shapes(net: InvariantNet) -> None:
    P = torch.from_numpy(np.stack([random_cloud(300, 0), random_cloud(300, 1)]))
    with torch.no_grad():
        logits = net(P)
        feats, glob = net.encode(P)
    assert logits.shape == (2, 300, 6) and logits.dtype == torch.float32
    assert feats.shape == (2, 300, net.point_channels)
    assert glob.shape == (2, net.global_channels)
    assert net.point_channels == net.config.point_channels == 64
    assert net.global_channels == 2 * net.config.levels[-1].out_channels


@pytest.mark.parametrize(
    "factory", [InvariantNetConfig, InvariantNetConfig.fast, InvariantNetConfig.tiny, InvariantNetConfig.original_size]
)
def test_config_round_trip(factory) -> None:
    cfg = factory()
    again = InvariantNetConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg
    assert again.to_dict() == cfg.to_dict()


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="unknown keys"):
        InvariantNetConfig.from_dict({"num_keypoints": 3, "bogus": 1})
    with pytest.raises(ValueError, match="strictly decrease"):
        InvariantNetConfig(
            levels=(
                InvariantLevelConfig(64, InvariantConvConfig(16)),
                InvariantLevelConfig(64, InvariantConvConfig(16)),
            ),
            ups=(InvariantUpConfig((16,)), InvariantUpConfig((16,))),
        )
    with pytest.raises(ValueError, match="one ups entry per level"):
        InvariantNetConfig(ups=(InvariantUpConfig((16,)),))
    with pytest.raises(ValueError, match="out must be >= 1"):
        InvariantConvConfig(out=0)
    with pytest.raises(ValueError, match="neighbors must be >= 0"):
        InvariantConvConfig(out=8, neighbors=-1)
    with pytest.raises(ValueError, match=r"taper must be in \(0, 1\]"):
        InvariantNetConfig(taper=0.0)
    with pytest.raises(ValueError, match="geometry_dtype must be"):
        InvariantNetConfig(geometry_dtype="float16")
    with pytest.raises(ValueError, match="num_keypoints: expected an integer"):
        InvariantNetConfig(num_keypoints=True)


def test_parameter_counts_of_the_two_configs() -> None:
    """The CPU default is small; original_size approximates SPRIN's ~28 M parameters."""
    torch.manual_seed(0)
    small = sum(p.numel() for p in InvariantNet(InvariantNetConfig()).parameters())
    big = sum(p.numel() for p in InvariantNet(InvariantNetConfig.original_size()).parameters())
    assert 1e5 < small < 1e6
    assert 24e6 < big < 32e6


def test_bad_inputs_raise(net: InvariantNet) -> None:
    with pytest.raises(ValueError, match=r"expected a \(B, N, 3\) tensor"):
        net(torch.zeros(10, 3))
    with pytest.raises(ValueError, match="floating-point tensor"):
        net(torch.zeros(1, 10, 3, dtype=torch.int64))
    bad = torch.zeros(1, 10, 3)
    bad[0, 3, 1] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        net(bad)
    P = torch.from_numpy(random_cloud(100, 0))[None]
    ind = net.compute_indices(P)
    with pytest.raises(ValueError, match="indices"):
        net(torch.from_numpy(random_cloud(90, 0))[None], ind)
    with pytest.raises(ValueError, match="indices"):
        net(P.expand(2, -1, -1), ind)


# ----------------------------------------------------------------------------------------------
# Invariance
# ----------------------------------------------------------------------------------------------

CLOUDS = {
    "random": lambda: random_cloud(512, 3),
    "bumpy_box": lambda: bumpy_box(512, 4),
    "centroid_point": lambda: with_centroid_point(bumpy_box(512, 5)),
    "duplicates": lambda: with_duplicates(random_cloud(512, 6), 40),
}


@pytest.mark.parametrize("name", sorted(CLOUDS))
def test_se3_and_scale_invariance_float32(net: InvariantNet, name: str) -> None:
    cloud = CLOUDS[name]()
    posed = torch.from_numpy(posed_copies(cloud, 20, seed=10))
    with torch.no_grad():
        ref = net(torch.from_numpy(cloud)[None])
        out = net(posed)
        feats, glob = net.encode(posed)
        ref_feats, ref_glob = net.encode(torch.from_numpy(cloud)[None])
    assert torch.isfinite(out).all()
    assert (out - ref).abs().max().item() < 1e-4
    assert (feats - ref_feats).abs().max().item() < 1e-4
    assert (glob - ref_glob).abs().max().item() < 1e-4
    # not trivially constant
    assert ref.std(dim=1).min().item() > 1e-3


def test_output_is_continuous_when_a_neighbour_set_switches(net: InvariantNet) -> None:
    """Two clouds 2e-7 apart whose k-NN sets differ (a neighbour crosses the edge of a level-1
    neighbourhood): the tapered weights keep the logits together. This is what a near-tie
    under float32 rounding of a rotated cloud looks like; hard k-NN gave errors of 1e-2."""
    cloud = bumpy_box(1024, 3).astype(np.float64)
    ind = net.compute_indices(torch.from_numpy(cloud)[None])
    k = net.config.levels[0].down.neighbors
    q = 10
    s_pt = cloud[int(ind.centres[0][0, q])]
    nb = ind.neighbors["q1s0"][0, q]
    j_in, j_out = int(nb[k - 1]), int(nb[k])  # last neighbour inside, first outside
    d_in = np.linalg.norm(cloud[j_in] - s_pt)
    u = (cloud[j_out] - s_pt) / np.linalg.norm(cloud[j_out] - s_pt)

    def place(factor: float) -> torch.Tensor:
        c = cloud.copy()
        c[j_out] = s_pt + u * d_in * factor
        return torch.from_numpy(c)[None]

    inside, outside = place(1 - 1e-6), place(1 + 1e-6)
    a, b = net.compute_indices(inside), net.compute_indices(outside)
    assert all(torch.equal(x, y) for x, y in zip(a.centres, b.centres))
    assert j_out in a.neighbors["q1s0"][0, q, :k].tolist() and j_out not in b.neighbors["q1s0"][0, q, :k].tolist()
    with torch.no_grad():
        err = (net(inside) - net(outside)).abs().max().item()
    assert err < 1e-4


def test_neighbor_weights_taper_to_zero_at_the_boundary() -> None:
    d = torch.tensor([[[0.0, 0.5, 0.8, 0.9, 0.99999, 1.0]]], dtype=torch.float64)
    w = neighbor_weights(d, taper=0.25, eps=1e-9)[0, 0]
    assert w.shape == (5,)
    assert w[:3].tolist() == pytest.approx([1.0, 1.0, 0.8 + 1e-6], abs=1e-6)
    assert w[4].item() < 1e-4  # next to the boundary: no jump when it swaps with the next point
    same = neighbor_weights(torch.zeros(1, 1, 4, dtype=torch.float64), 0.25, 1e-6)
    assert torch.isfinite(same).all() and (same > 0).all()  # coincident points: uniform


def test_invariance_is_exact_in_float64() -> None:
    """With a float64 network and input, the only error left is rounding (~1e-12)."""
    torch.manual_seed(0)
    model = InvariantNet(InvariantNetConfig.tiny()).double().eval()
    cloud = bumpy_box(300, 7).astype(np.float64)
    posed = torch.from_numpy(posed_copies(cloud, 10, seed=11, dtype=np.float64))
    with torch.no_grad():
        ref = model(torch.from_numpy(cloud)[None])
        out = model(posed)
    assert out.dtype == torch.float64
    assert (out - ref).abs().max().item() < 1e-9


def test_chirality() -> None:
    """chiral=True tells a cloud from its mirror image; chiral=False is O(3)-invariant."""
    cloud = bumpy_box(300, 8)
    mirror = cloud * np.array([1.0, -1.0, 1.0], dtype=np.float32)
    pair = torch.from_numpy(np.stack([cloud, mirror]))
    for chiral in (True, False):
        torch.manual_seed(0)
        model = InvariantNet(dataclasses.replace(InvariantNetConfig.tiny(), chiral=chiral)).eval()
        with torch.no_grad():
            out = model(pair)
        diff = (out[0] - out[1]).abs().max().item()
        if chiral:
            assert diff > 1e-3
        else:
            assert diff < 1e-4


def test_precomputed_indices_are_pose_independent(net: InvariantNet) -> None:
    cloud = bumpy_box(400, 9)
    posed = torch.from_numpy(posed_copies(cloud, 3, seed=12))
    ind = net.compute_indices(torch.from_numpy(cloud)[None])
    ind_posed = net.compute_indices(posed)
    for a, b in zip(ind.centres, ind_posed.centres):
        assert torch.equal(a.expand_as(b), b)
    for key, t in ind.neighbors.items():
        assert torch.equal(t.expand_as(ind_posed.neighbors[key]), ind_posed.neighbors[key]), key
    batch = InvariantIndices.cat([ind] * 3)
    assert batch.batch_size == 3
    with torch.no_grad():
        assert torch.equal(net(posed, batch), net(posed))
        assert torch.equal(net(posed[1:2], batch.select([1])), net(posed[1:2]))


# ----------------------------------------------------------------------------------------------
# Determinism, batching, degenerate clouds, training mode
# ----------------------------------------------------------------------------------------------


def test_deterministic(net: InvariantNet) -> None:
    P = torch.from_numpy(np.stack([bumpy_box(512, 1), random_cloud(512, 2)]))
    with torch.no_grad():
        assert torch.equal(net(P), net(P))


def test_batched_equals_per_cloud(net: InvariantNet) -> None:
    P = torch.from_numpy(np.stack([bumpy_box(400, 1), random_cloud(400, 2), with_duplicates(random_cloud(400, 3), 9)]))
    with torch.no_grad():
        batched = net(P)
        single = torch.cat([net(P[i : i + 1]) for i in range(len(P))])
    assert (batched - single).abs().max().item() < 1e-5


DEGENERATE = {
    "centroid_point": lambda: with_centroid_point(random_cloud(200, 0)),
    "exact_centroid": lambda: np.concatenate([np.zeros((1, 3)), np.eye(3), -np.eye(3)]).astype(np.float32),
    "duplicates": lambda: np.repeat(random_cloud(20, 1), 10, axis=0),
    "all_identical": lambda: np.ones((50, 3), dtype=np.float32),
    "collinear": lambda: np.stack([np.linspace(-1, 1, 40)] * 3, axis=1).astype(np.float32),
    "fewer_than_k": lambda: random_cloud(5, 2),
    "two_points": lambda: random_cloud(2, 3),
    "one_point": lambda: random_cloud(1, 4),
}


@pytest.mark.parametrize("name", sorted(DEGENERATE))
def test_degenerate_clouds_are_finite_forward_and_backward(name: str) -> None:
    torch.manual_seed(0)
    model = InvariantNet(InvariantNetConfig(num_keypoints=4)).train()
    P = torch.from_numpy(DEGENERATE[name]())[None].clone().requires_grad_(True)
    logits = model(P)
    feats, glob = model.encode(P)
    assert logits.shape == (1, P.shape[1], 4)
    assert torch.isfinite(logits).all() and torch.isfinite(feats).all() and torch.isfinite(glob).all()
    (logits.square().mean() + glob.square().mean()).backward()
    assert torch.isfinite(P.grad).all()
    for pname, p in model.named_parameters():
        assert p.grad is None or torch.isfinite(p.grad).all(), pname


def test_pair_invariants_degenerate_values() -> None:
    s = torch.zeros(1, 1, 3, dtype=torch.float64, requires_grad=True)  # query at the origin
    r = torch.zeros(1, 1, 2, 3, dtype=torch.float64)
    r[0, 0, 1] = torch.tensor([0.5, 0.0, 0.0], dtype=torch.float64)  # r == s for the first pair
    r.requires_grad_(True)
    g = pair_invariants(s, r, scale=0.5, eps=1e-3, chiral=True)
    assert g.shape == (1, 1, 2, 13)
    assert torch.isfinite(g).all()
    cos_cols = [0, 7, 8, 10, 11, 12]  # those with s = 0 or r - s = 0 (the angle at m is 0: cos 1)
    assert g[0, 0, 0, cos_cols].abs().max().item() < 1e-12  # zero vectors: cosines 0
    assert g[0, 0, 0, 9].item() == pytest.approx(1.0, abs=0.02)  # softened norms: 0.99
    g.sum().backward()
    assert torch.isfinite(s.grad).all() and torch.isfinite(r.grad).all()


def test_pair_invariants_values() -> None:
    s = torch.tensor([[[1.0, 0.0, 0.0]]], dtype=torch.float64)
    r = torch.tensor([[[[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]]]], dtype=torch.float64)
    g = pair_invariants(s, r, scale=1.0, eps=1e-6, chiral=True, local_eps=1e-6)[0, 0]
    m = r[0, 0].mean(0)
    assert g[0, 0].item() == pytest.approx(0.0, abs=1e-9)  # s is orthogonal to r0
    assert g[1, 0].item() == pytest.approx(1 / math.sqrt(2))
    assert g[0, 2].item() == pytest.approx(1.0) and g[1, 2].item() == pytest.approx(math.sqrt(2))
    assert g[0, 3].item() == pytest.approx(m.norm().item())
    assert g[0, 4].item() == pytest.approx(math.sqrt(2))  # |r0 - s|
    a, b = r[0, 0, 0] - s[0, 0], m - s[0, 0]
    assert g[0, 7].item() == pytest.approx((a @ b / a.norm() / b.norm()).item())
    det = torch.linalg.det(torch.stack([s[0, 0], a, b]))
    assert g[0, 12].item() == pytest.approx((det / (a.norm() * b.norm())).item())


def test_batch_of_one_trains() -> None:
    torch.manual_seed(0)
    model = InvariantNet(InvariantNetConfig(num_keypoints=3)).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    P = torch.from_numpy(random_cloud(256, 0))[None]
    y = torch.zeros(1, 256, 3)
    y[0, :10] = 1.0
    losses = []
    for _ in range(3):
        loss = F.binary_cross_entropy_with_logits(model(P), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert all(math.isfinite(v) for v in losses) and losses[-1] < losses[0]


def test_gradients_reach_every_parameter() -> None:
    torch.manual_seed(0)
    model = InvariantNet(InvariantNetConfig(num_keypoints=5)).train()
    P = torch.from_numpy(np.stack([bumpy_box(400, 0), random_cloud(400, 1)]))
    y = (torch.rand(2, 400, 5, generator=torch.Generator().manual_seed(0)) < 0.05).float()
    F.binary_cross_entropy_with_logits(model(P), y).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, name
        assert p.grad.abs().sum().item() > 0, name


# ----------------------------------------------------------------------------------------------
# FPS
# ----------------------------------------------------------------------------------------------


def test_fps_matches_the_geometry_module() -> None:
    P = torch.from_numpy(np.stack([random_cloud(700, 0), bumpy_box(700, 1)]).astype(np.float64))
    idx, rows = farthest_point_sampling_rows(P, 128)
    assert torch.equal(idx, farthest_point_sampling_torch(P, 128))
    expect = ((P.unsqueeze(1) - P[torch.arange(2)[:, None], idx].unsqueeze(2)) ** 2).sum(-1)
    assert torch.allclose(rows, expect, atol=1e-12)
    idx_t, rows_t = _fps_torch(P, 128)  # the non-CPU code path
    assert torch.equal(idx, idx_t) and torch.allclose(rows, rows_t, atol=1e-12)
    assert farthest_point_sampling_rows(P[:, :10], 50)[0].shape == (2, 10)  # clamped to N


def test_forward_geometry_in_parts(net: InvariantNet) -> None:
    """The geometry of a forward pass, piece by piece: levels, cached neighbourhoods, weights,
    a convolution, the interpolation, and the pieces composed into the network's output."""
    cfg = net.config
    P = torch.from_numpy(np.stack([bumpy_box(300, 0), random_cloud(300, 1)]))
    g = ForwardGeometry.build(P, cfg, torch.float32)
    assert g.sizes == [300, 256, 64] and len(g.xyz) == 3
    assert torch.equal(g.xyz[0], normalize_clouds(P))
    for level, centres in enumerate(g.indices.centres, start=1):
        assert torch.equal(g.xyz[level], gather(g.xyz[level - 1], centres))
    feats = g.input_features()
    assert feats.shape == (2, 300, 2) and torch.equal(feats[..., 0], torch.ones(2, 300))
    assert torch.allclose(feats[..., 1].double(), g.xyz[0].norm(dim=-1), atol=1e-6)

    down = cfg.levels[0].down  # k-NN convolution: tapered, normalised weights
    nb = g.neighbourhood(1, 0, down)
    assert g.neighbourhood(1, 0, down) is nb  # built once, shared by layers on the same neighbourhood
    k = down.neighbors
    assert nb.geo.shape == (2, 256, k, cfg.num_geometric_features) and nb.geo.dtype == torch.float32
    assert torch.equal(nb.index, g.indices.neighbors["q1s0"][..., :k])
    assert torch.equal(nb.neighbours, gather(g.xyz[0], nb.index))
    assert torch.allclose(nb.weights.sum(-1), torch.ones(2, 256))
    assert torch.all(nb.weights[..., :-1] >= nb.weights[..., 1:] - 1e-6)  # nearest weigh most
    every = g.neighbourhood(2, 2, cfg.levels[1].convs[0])  # all-point convolution
    assert every.index is None and every.weights is None and every.neighbours.shape == (2, 64, 64, 3)

    f1 = g.conv(net.downs[0], 1, 0, feats)
    expect = net.downs[0](nb.geo, feats, nb.index, nb.weights)
    assert f1.shape == (2, 256, down.out_channels) and torch.equal(f1, expect)
    up = g.interpolate(f1, 0, 1)
    assert up.shape == (2, 300, f1.shape[-1])
    same = g.xyz[0][:, :, None] == g.xyz[1][:, None]  # a level-0 point that is a centre gets ~its features
    i0, c0 = same[0].all(-1).nonzero()[0].tolist()
    assert torch.allclose(up[0, i0], f1[0, c0], atol=1e-2)  # weight 1/eps against 1/d of the others

    with torch.no_grad():
        feats_net, glob_net = net.encode(P, g.indices)
    assert feats_net.shape == (2, 300, net.point_channels) and glob_net.shape == (2, net.global_channels)
    with torch.no_grad():
        assert torch.equal(net(P), net.head_out(net.head_mlp(feats_net)))


def test_indices_function_matches_method(net: InvariantNet) -> None:
    P = torch.from_numpy(random_cloud(300, 0))[None]
    a, b = compute_invariant_indices(P, net.config), net.compute_indices(P * 3.0 + 1.0)
    assert all(torch.equal(x, y) for x, y in zip(a.centres, b.centres))
    assert all(torch.equal(a.neighbors[k], b.neighbors[k]) for k in a.neighbors)
    X = normalize_clouds(P * 5.0 + 2.0)
    assert X.norm(dim=-1).max().item() == pytest.approx(1.0)
    assert X.mean(dim=1).abs().max().item() < 1e-12


# ----------------------------------------------------------------------------------------------
# Learning
# ----------------------------------------------------------------------------------------------


def _learning_set(n_clouds: int, n_points: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Random bumpy boxes of varied proportions; targets: (0) points in the outer shell
    (normalised norm > 0.7), (1) points within 0.35 of the point farthest from the centroid."""
    clouds, targets = [], []
    rng = np.random.default_rng(0)
    for i in range(n_clouds):
        P = bumpy_box(n_points, 100 + i).astype(np.float64) * rng.uniform(0.6, 1.4, 3)
        X = P - P.mean(0)
        X /= np.linalg.norm(X, axis=1).max()
        far = X[np.argmax(np.linalg.norm(X, axis=1))]
        t = np.stack([np.linalg.norm(X, axis=1) > 0.7, np.linalg.norm(X - far, axis=1) < 0.35], axis=1)
        clouds.append(P.astype(np.float32))
        targets.append(t.astype(np.float32))
    return torch.from_numpy(np.stack(clouds)), torch.from_numpy(np.stack(targets))


def test_tiny_network_learns_an_invariant_target() -> None:
    torch.manual_seed(0)
    model = InvariantNet(InvariantNetConfig.tiny(num_keypoints=2)).train()
    P, Y = _learning_set(16, 256)
    ind = [model.compute_indices(P[i : i + 1]) for i in range(len(P))]
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    rng = np.random.default_rng(0)
    pos_weight = ((1 - Y).sum((0, 1)) / Y.sum((0, 1))).clamp(max=10.0)

    def loss_of(batch: list[int], posed: torch.Tensor) -> torch.Tensor:
        logits = model(posed, InvariantIndices.cat([ind[i] for i in batch]))
        return F.binary_cross_entropy_with_logits(logits, Y[batch], pos_weight=pos_weight)

    losses = []
    for step in range(100):
        batch = rng.choice(16, 8, replace=False).tolist()
        R = torch.from_numpy(random_rotations(8, rng)).float()
        loss = loss_of(batch, P[batch] @ R.transpose(1, 2))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    first, last = np.mean(losses[:10]), np.mean(losses[-10:])
    assert last < 0.5 * first, (first, last)
    # and it generalises to new poses of the training clouds: per-point accuracy
    model.eval()
    with torch.no_grad():
        posed = torch.from_numpy(np.stack([posed_copies(P[i].numpy(), 1, seed=50 + i)[0] for i in range(16)]))
        pred = model(posed) > 0
    acc = (pred == Y.bool()).float().mean().item()
    assert acc > 0.9, acc
