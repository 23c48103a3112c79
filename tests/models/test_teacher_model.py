"""Teacher network (PointNet++ MSG + Skeleton Merger), its composite Chamfer loss and configs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from useek.models import (
    PointNet2,
    PointNet2Config,
    PointNet2Indices,
    SetAbstractionConfig,
    SkeletonLossConfig,
    SkeletonMerger,
    SkeletonMergerConfig,
    compute_indices,
    count_parameters,
    estimate_flops,
)
from useek.models.pointnet2 import SafeBatchNorm1d
from useek.training.skeleton_loss import composite_chamfer_loss, skeleton_merger_loss

N_POINTS = 256


def tiny_encoder() -> PointNet2Config:
    return PointNet2Config(
        levels=(
            SetAbstractionConfig(64, (0.2, 0.4), (8, 16), ((16, 16), (16, 32))),
            SetAbstractionConfig(16, (0.4, 0.8), (8, 16), ((32, 64), (32, 64))),
        ),
        fp_mlps=((64,), (32,)),
        num_points=N_POINTS,
    )


def tiny_config(k: int = 4) -> SkeletonMergerConfig:
    return SkeletonMergerConfig(
        num_keypoints=k, encoder=tiny_encoder(), head_hidden=(32,), activation_mlp=(32,), skeleton_samples=12
    )


def procedural_clouds(count: int, n: int = N_POINTS, seed: int = 0) -> torch.Tensor:
    """Noisy boxes and ellipsoids with random proportions, normalised to the unit sphere."""
    rng = np.random.default_rng(seed)
    clouds = []
    for i in range(count):
        dims = rng.uniform(0.3, 1.0, size=3)
        if i % 2 == 0:  # box surface: pick a face per point
            p = rng.uniform(-1.0, 1.0, size=(n, 3))
            axis = rng.integers(0, 3, size=n)
            p[np.arange(n), axis] = rng.choice([-1.0, 1.0], size=n)
            p *= dims
        else:  # ellipsoid surface
            p = rng.normal(size=(n, 3))
            p /= np.linalg.norm(p, axis=1, keepdims=True)
            p *= dims
        p += rng.normal(scale=0.01, size=p.shape)
        p -= p.mean(0)
        p /= np.linalg.norm(p, axis=1).max()
        clouds.append(p)
    return torch.as_tensor(np.stack(clouds), dtype=torch.float32)


def random_rotation(seed: int) -> torch.Tensor:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return torch.as_tensor(q)


@pytest.fixture(scope="module")
def clouds() -> torch.Tensor:
    return procedural_clouds(24)


# ----------------------------------------------------------------------------------------------
# Shapes and keypoint properties
# ----------------------------------------------------------------------------------------------


def test_encoder_shapes(clouds):
    torch.manual_seed(0)
    enc = PointNet2(tiny_encoder())
    feats, glob = enc(clouds[:3])
    assert feats.shape == (3, N_POINTS, enc.point_channels)
    assert glob.shape == (3, enc.global_channels) == (3, 128)
    assert torch.isfinite(feats).all() and torch.isfinite(glob).all()


def test_skeleton_merger_output_shapes(clouds):
    torch.manual_seed(0)
    cfg = tiny_config(k=5)
    model = SkeletonMerger(cfg)
    out = model(clouds[:2])
    P, S = cfg.num_pairs, cfg.skeleton_samples
    assert P == 10
    assert out.keypoints.shape == (2, 5, 3)
    assert out.weights.shape == (2, 5, N_POINTS)
    assert out.skeletons.shape == (2, P, S, 3)
    assert out.activations.shape == (2, P)
    assert out.offsets.shape == (P, S, 3)
    assert out.scores.shape == (2, N_POINTS, 5)
    assert ((out.activations > 0) & (out.activations < 1)).all()


def test_keypoints_are_convex_combinations(clouds):
    torch.manual_seed(1)
    model = SkeletonMerger(tiny_config())
    x = clouds[:4]
    out = model(x)
    W = out.weights
    assert (W >= 0).all()
    torch.testing.assert_close(W.sum(-1), torch.ones(4, 4), atol=1e-5, rtol=0)
    torch.testing.assert_close(out.keypoints, torch.bmm(W, x), atol=1e-6, rtol=0)
    lo, hi = x.min(1).values.unsqueeze(1), x.max(1).values.unsqueeze(1)
    assert ((out.keypoints >= lo - 1e-5) & (out.keypoints <= hi + 1e-5)).all()


def test_skeletons_join_keypoint_pairs(clouds):
    torch.manual_seed(2)
    model = SkeletonMerger(tiny_config())
    with torch.no_grad():
        model.offsets.zero_()
    out = model(clouds[:2])
    i, j = model.pair_index
    torch.testing.assert_close(out.skeletons[:, :, 0], out.keypoints[:, i])
    torch.testing.assert_close(out.skeletons[:, :, -1], out.keypoints[:, j])
    mid = out.skeletons.shape[2] // 2
    t = mid / (out.skeletons.shape[2] - 1)
    torch.testing.assert_close(out.skeletons[:, :, mid], (1 - t) * out.keypoints[:, i] + t * out.keypoints[:, j])


def test_batch_of_one_in_train_mode(clouds):
    torch.manual_seed(3)
    model = SkeletonMerger(tiny_config())
    model.train()
    bn = model.activation_mlp.norms[0]
    before = bn.running_mean.clone()
    out = model(clouds[:1])
    loss, _ = skeleton_merger_loss(clouds[:1], out)
    loss.backward()
    assert torch.isfinite(loss)
    torch.testing.assert_close(bn.running_mean, before)  # single row: running stats untouched


def test_safe_batchnorm_single_row_uses_running_stats():
    bn = SafeBatchNorm1d(4)
    bn.running_mean.fill_(1.0)
    bn.running_var.fill_(4.0)
    bn.train()
    y = bn(torch.full((1, 4), 3.0))
    torch.testing.assert_close(y, torch.full((1, 4), 1.0), atol=1e-4, rtol=0)  # (3 - 1) / 2
    assert bn(torch.randn(5, 4)).shape == (5, 4)


def test_eval_forward_is_deterministic(clouds):
    torch.manual_seed(4)
    model = SkeletonMerger(tiny_config())
    model.train()
    model(clouds[:8])  # move the running statistics away from their init
    model.eval()
    a = model(clouds[:3])
    b = model(clouds[:3])
    for x, y in zip(a, b):
        assert torch.equal(x, y)


def test_rejects_bad_input():
    model = SkeletonMerger(tiny_config())
    with pytest.raises(ValueError, match=r"expected a \(B, N, 3\) tensor"):
        model(torch.zeros(2, N_POINTS, 2))
    with pytest.raises(ValueError, match="fewer than the 64 centres"):
        model(torch.zeros(2, 32, 3))  # fewer points than the first level's 64 centres
    with pytest.raises(ValueError, match=r"expected a \(B, N, 3\) tensor"):
        model(torch.zeros(N_POINTS, 3))


# ----------------------------------------------------------------------------------------------
# Encoder internals: exact rewrites, precomputed indices, pose independence
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("normalize_offsets,xyz_skip", [(True, True), (False, False)])
def test_fast_forward_matches_reference(clouds, normalize_offsets, xyz_skip):
    torch.manual_seed(5)
    base = tiny_encoder()
    cfg = PointNet2Config(
        levels=base.levels, fp_mlps=base.fp_mlps, num_points=N_POINTS,
        normalize_offsets=normalize_offsets, xyz_skip=xyz_skip,
    )
    enc = PointNet2(cfg).double()
    x = clouds[:3].double()
    for mode in ("train", "eval"):
        enc.train(mode == "train")
        fast = enc(x)
        ref = enc.forward_reference(x)
        torch.testing.assert_close(fast.point_features, ref.point_features, atol=1e-9, rtol=1e-9)
        torch.testing.assert_close(fast.global_features, ref.global_features, atol=1e-9, rtol=1e-9)


def test_precomputed_indices_give_same_output(clouds):
    torch.manual_seed(6)
    model = SkeletonMerger(tiny_config()).eval()
    x = clouds[:4]
    idx = model.compute_indices(x)
    a, b = model(x), model(x, idx)
    assert torch.equal(a.keypoints, b.keypoints) and torch.equal(a.activations, b.activations)
    # per-cloud indices (as a data set would cache them) concatenate into the batch's
    per_cloud = [compute_indices(x[i : i + 1], model.config.encoder) for i in range(4)]
    c = model(x, PointNet2Indices.cat(per_cloud))
    torch.testing.assert_close(c.keypoints, a.keypoints)
    sub = idx.select([2, 0])
    torch.testing.assert_close(model(x[[2, 0]], sub).keypoints, a.keypoints[[2, 0]])
    with pytest.raises(ValueError, match="indices do not match the batch"):
        model(x[:2], idx)


def test_neighbour_structure_is_pose_independent(clouds):
    x = clouds[:2].double()
    R = random_rotation(7)
    y = x @ R.T + torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64)
    y = y - y.mean(1, keepdim=True)  # the encoder sees normalised clouds
    a, b = compute_indices(x, tiny_encoder()), compute_indices(y, tiny_encoder())
    for u, v in zip(a.centres, b.centres):
        assert torch.equal(u, v)
    for gu, gv in zip(a.groups, b.groups):
        for u, v in zip(gu, gv):
            assert torch.equal(u.sort(-1).values, v.sort(-1).values)
    for u, v in zip(a.interp, b.interp):
        assert torch.equal(u.sort(-1).values, v.sort(-1).values)


def test_ball_groups_stay_inside_radius(clouds):
    cfg = tiny_encoder()
    x = clouds[:2]
    idx = compute_indices(x, cfg)
    centres = torch.gather(x, 1, idx.centres[0].unsqueeze(-1).expand(-1, -1, 3))
    for radius, group in zip(cfg.levels[0].radii, idx.groups[0]):
        members = torch.gather(x, 1, group.reshape(2, -1, 1).expand(-1, -1, 3)).view(*group.shape, 3)
        dist = (members - centres.unsqueeze(2)).norm(dim=-1)
        assert (dist <= radius + 1e-5).all()
        assert torch.equal(group[..., 0], idx.centres[0])  # the nearest point is the centre itself


# ----------------------------------------------------------------------------------------------
# Loss
# ----------------------------------------------------------------------------------------------


def _reference_loss(points, skeletons, activations, offsets, penalty=20.0, wreg=0.01, eps=1e-4):
    """Literal per-pair, per-step transcription of the composite Chamfer definition."""
    B, P = activations.shape
    fid = 0.0
    per_pair = []
    for p in range(P):
        d = torch.sqrt(eps + ((points.unsqueeze(2) - skeletons[:, p].unsqueeze(1)) ** 2).sum(-1))  # (B, N, S)
        fid = fid + (d.min(1).values.mean(-1) * activations[:, p]).mean() / P
        per_pair.append(d.min(2).values)  # (B, N)
    stacked = torch.stack(per_pair)  # (P, B, N)
    sorted_d, order = stacked.sort(dim=0)
    remaining = torch.ones_like(sorted_d[0])
    cov = 0.0
    act = activations.unsqueeze(-1).expand(-1, -1, points.shape[1])  # (B, P, N)
    for j in range(P):
        a_j = torch.gather(act, 1, order[j].unsqueeze(1)).squeeze(1)
        w = torch.minimum(remaining, a_j)
        cov = cov + (sorted_d[j] * w).mean()
        remaining = remaining - w
    return fid + cov + penalty * remaining.mean() + wreg * (offsets**2).sum()


def test_loss_matches_reference_values_and_gradients():
    g = torch.Generator().manual_seed(8)
    B, N, P, S = 3, 50, 6, 7
    points = torch.rand(B, N, 3, generator=g, dtype=torch.float64)
    skel = torch.rand(B, P, S, 3, generator=g, dtype=torch.float64).requires_grad_()
    offsets = (0.01 * torch.randn(P, S, 3, generator=g, dtype=torch.float64)).requires_grad_()
    for scale in (0.1, 0.6):  # activation mass below and above 1
        logits = torch.randn(B, P, generator=g, dtype=torch.float64)
        act = (scale * torch.sigmoid(logits)).requires_grad_()
        total, parts = composite_chamfer_loss(points, skel, act, offsets)
        ref = _reference_loss(points, skel, act, offsets)
        torch.testing.assert_close(total, ref)
        grads = torch.autograd.grad(total, (skel, act, offsets))
        ref_grads = torch.autograd.grad(ref, (skel, act, offsets))
        for a, b in zip(grads, ref_grads):
            torch.testing.assert_close(a, b)
        assert (parts["uncovered"] > 0) == (act.sum(-1) < 1).any()


def test_loss_parts_on_hand_made_case():
    # a cloud exactly on one skeleton with activation 1: covered at distance sqrt(eps)
    t = torch.linspace(0, 1, 20)
    line = torch.stack([t, torch.zeros_like(t), torch.zeros_like(t)], -1)
    points = line.unsqueeze(0)
    skel = line.view(1, 1, 20, 3)
    total, parts = composite_chamfer_loss(points, skel, torch.ones(1, 1), torch.zeros(1, 20, 3))
    torch.testing.assert_close(parts["coverage"], torch.tensor(0.01))
    torch.testing.assert_close(parts["fidelity"], torch.tensor(0.01))
    assert parts["uncovered"] == 0 and parts["offsets"] == 0
    # activation 0.3: 0.7 of the unit mass uncovered, x20
    _, parts = composite_chamfer_loss(points, skel, torch.full((1, 1), 0.3), None)
    torch.testing.assert_close(parts["uncovered"], torch.tensor(14.0))
    torch.testing.assert_close(parts["coverage"], torch.tensor(0.003))


def test_loss_parts_finite_nonnegative_and_sum(clouds):
    torch.manual_seed(9)
    model = SkeletonMerger(tiny_config())
    out = model(clouds[:4])
    total, parts = skeleton_merger_loss(clouds[:4], out, SkeletonLossConfig())
    for name in ("fidelity", "coverage", "uncovered", "offsets"):
        assert torch.isfinite(parts[name]) and parts[name] >= 0, name
    torch.testing.assert_close(total, parts["fidelity"] + parts["coverage"] + parts["uncovered"] + parts["offsets"])
    assert parts["total"] is total


def test_loss_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"activations: expected \(2, 3\)"):
        composite_chamfer_loss(torch.zeros(2, 10, 3), torch.zeros(2, 3, 4, 3), torch.zeros(2, 4))
    with pytest.raises(ValueError, match="skeletons: expected .* with B=2"):
        composite_chamfer_loss(torch.zeros(2, 10, 3), torch.zeros(1, 3, 4, 3), torch.zeros(1, 3))


# ----------------------------------------------------------------------------------------------
# Training
# ----------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_tiny_model_trains(clouds):
    torch.manual_seed(10)
    model = SkeletonMerger(tiny_config())
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    indices = [model.compute_indices(clouds[i : i + 1]) for i in range(len(clouds))]
    all_indices = PointNet2Indices.cat(indices)

    def full_loss() -> float:
        with torch.no_grad():
            return skeleton_merger_loss(clouds, model(clouds, all_indices))[0].item()

    before = full_loss()
    gen = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(30):
        batch = torch.randperm(len(clouds), generator=gen)[:12]
        x = clouds[batch]
        out = model(x, PointNet2Indices.cat([indices[i] for i in batch.tolist()]))
        loss, parts = skeleton_merger_loss(x, out)
        opt.zero_grad()
        loss.backward()
        opt.step()
        assert all(torch.isfinite(v) for v in parts.values())
        losses.append(loss.item())
    after = full_loss()
    assert np.mean(losses[-5:]) < 0.85 * np.mean(losses[:5]), losses
    assert after < 0.8 * before, (before, after)


# ----------------------------------------------------------------------------------------------
# Configs and profiling
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "cfg", [SkeletonMergerConfig(), SkeletonMergerConfig.original(6), tiny_config()], ids=["cpu", "original", "tiny"]
)
def test_config_round_trip(cfg):
    data = json.loads(json.dumps(cfg.to_dict()))
    back = SkeletonMergerConfig.from_dict(data)
    assert back == cfg
    assert PointNet2Config.from_dict(json.loads(json.dumps(cfg.encoder.to_dict()))) == cfg.encoder
    loss_cfg = SkeletonLossConfig(coverage_penalty=10.0)
    assert SkeletonLossConfig.from_dict(json.loads(json.dumps(loss_cfg.to_dict()))) == loss_cfg


def test_config_validation():
    with pytest.raises(ValueError, match="num_keypoints must be >= 2"):
        SkeletonMergerConfig(num_keypoints=1)
    with pytest.raises(ValueError, match="one entry per scale"):
        SetAbstractionConfig(16, (0.1, 0.2), (16,), ((8,), (8,)))
    with pytest.raises(ValueError, match="centre counts must strictly decrease"):
        PointNet2Config(levels=tiny_encoder().levels[::-1], fp_mlps=((8,), (8,)), num_points=256)
    with pytest.raises(ValueError, match=r"unknown keys \['bogus'\]"):
        SkeletonMergerConfig.from_dict({"num_keypoints": 4, "bogus": 1})


def test_original_config_sizes():
    cfg = SkeletonMergerConfig.original(10)
    enc = cfg.encoder
    assert [lv.centres for lv in enc.levels] == [1024, 256, 64, 16]
    assert [lv.radii for lv in enc.levels] == [(0.05, 0.1), (0.1, 0.2), (0.2, 0.4), (0.4, 0.8)]
    assert all(lv.samples == (16, 32) for lv in enc.levels)
    assert [lv.out_channels for lv in enc.levels] == [96, 256, 512, 1024]
    assert enc.num_points == 2048 and enc.global_channels == 1024 and enc.point_channels == 128
    assert cfg.activation_mlp == (512, 256)


def test_original_config_runs_one_forward():
    torch.manual_seed(11)
    model = SkeletonMerger(SkeletonMergerConfig.original(10)).eval()
    x = procedural_clouds(1, n=2048, seed=3)
    with torch.no_grad():
        out = model(x)
    assert out.keypoints.shape == (1, 10, 3) and out.skeletons.shape == (1, 45, 64, 3)
    assert torch.isfinite(out.keypoints).all()


def test_parameter_and_flop_counters(clouds):
    torch.manual_seed(12)
    model = SkeletonMerger(tiny_config())
    n = count_parameters(model)
    assert n == sum(p.numel() for p in model.parameters()) > 0
    model.offsets.requires_grad_(False)
    assert count_parameters(model) == n - model.offsets.numel()
    assert count_parameters(model, trainable_only=False) == n
    model.eval()
    fwd = estimate_flops(model, clouds[:1])
    fwd2 = estimate_flops(model, clouds[:2])
    assert fwd > 0 and math.isclose(fwd2, 2 * fwd, rel_tol=0.05)
    model.train()
    both = estimate_flops(model, (clouds[:2],), backward=True)
    assert both > 2 * fwd2
    assert all(p.grad is None for p in model.parameters())


def test_configs_are_strict_about_integers_and_bools():
    """One validator (useek.checks) for the teacher's and the student's configs: no silent
    rounding of 256.7 to 256, no True for 1, and the message names the field."""
    from useek.models.invariant import InvariantLevelConfig

    level = SetAbstractionConfig(64, (0.2,), (16,), ((32, 64),))
    assert SetAbstractionConfig(64.0, (0.2,), (16,), ((32, 64),)) == level  # an integral float is an integer
    with pytest.raises(ValueError, match=r"centres: expected an integer, got 256.7"):
        SetAbstractionConfig(256.7, (0.2,), (16,), ((32, 64),))
    with pytest.raises(ValueError, match=r"samples entry: expected an integer, got True"):
        SetAbstractionConfig(64, (0.2,), (True,), ((32, 64),))
    with pytest.raises(ValueError, match=r"radii entry must be in \(0, inf\)"):
        SetAbstractionConfig(64, (0.0,), (16,), ((32, 64),))
    with pytest.raises(ValueError, match=r"centres: expected an integer, got 256.7"):
        InvariantLevelConfig.from_dict({"centres": 256.7, "down": {"out": 8}})
    with pytest.raises(ValueError, match=r"num_points: expected an integer, got True"):
        PointNet2Config(num_points=True)
    with pytest.raises(ValueError, match=r"xyz_skip: expected a bool, got 1"):
        PointNet2Config(xyz_skip=1)
    with pytest.raises(ValueError, match=r"skeleton_samples: expected an integer"):
        SkeletonMergerConfig(skeleton_samples="32")
    with pytest.raises(ValueError, match=r"head_dropout must be in \[0, 1\)"):
        SkeletonMergerConfig(head_dropout=1.0)
    with pytest.raises(ValueError, match=r"offset_weight must be in \[0, inf\)"):
        SkeletonLossConfig(offset_weight=-1.0)
