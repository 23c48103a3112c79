"""NDF occupancy fitting: one batch is fitted to near-zero loss, the IoU metric on shapes of
known volume, and the latent of an asymmetric shape spreads off one axis."""

from __future__ import annotations

import math

import numpy as np
import torch

from useek.baselines.ndf.model import NDFConfig, NDFNet, latent_singular_values, normalize
from useek.baselines.ndf.training import occupancy_iou, occupancy_loss
from useek.training.loop import overfit_batch


class _BoxTask:
    """Boxes of random sizes: clouds on their surface, queries uniform about them, occupancy
    exact (a TrainingTask without meshes)."""

    kind = "ndf"

    def __init__(self, shapes: int, points: int = 128, queries: int = 256, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        half = rng.uniform(0.15, 0.6, size=(shapes, 1, 3))
        faces = rng.uniform(-1, 1, size=(shapes, points, 3))
        axis = rng.integers(0, 3, size=(shapes, points))
        np.put_along_axis(faces, axis[..., None], np.sign(np.take_along_axis(faces, axis[..., None], -1)), -1)
        clouds = torch.tensor(faces * half, dtype=torch.float32)
        q = torch.tensor(rng.uniform(-0.8, 0.8, size=(shapes, queries, 3)), dtype=torch.float32)
        self.points, _, scale = normalize(clouds)
        self.queries = q / scale
        self.occupancy = (q.abs() <= torch.tensor(half, dtype=torch.float32)).all(-1).float()
        self.n_train, self.n_val = shapes, 0

    def build_model(self) -> NDFNet:
        return NDFNet(NDFConfig(hidden=16, latent=8, decoder=(64, 64), neighbours=8))

    def batch(self, split, indices, generator):
        return {"points": self.points[indices], "queries": self.queries[indices], "occupancy": self.occupancy[indices]}

    def loss(self, model, batch):
        return occupancy_loss(model, batch)

    def run_config(self):
        return {"kind": self.kind}


def test_one_batch_is_fitted_to_near_zero_loss():
    torch.set_num_threads(1)
    task = _BoxTask(2)
    history = overfit_batch(task, shapes=2, steps=400, lr=3e-3, seed=0)
    assert history[0]["loss"] > 0.5
    assert history[-1]["loss"] < 0.05
    assert history[-1]["accuracy"] > 0.97 and history[-1]["iou"] > 0.75
    assert overfit_batch(task, shapes=2, steps=5, lr=3e-3, seed=0) == history[:5]  # the seed fixes it


def _uniform(n: int, seed: int = 0) -> torch.Tensor:
    return torch.tensor(np.random.default_rng(seed).uniform(-1, 1, size=(n, 3)))


def test_occupancy_iou_of_spheres_and_boxes():
    q = _uniform(400_000)
    r = q.norm(dim=-1)
    # concentric spheres of radius 1 and 0.8: IoU = 0.8^3; the ball itself: 1
    iou = occupancy_iou(torch.stack([r <= 0.8, r <= 1.0]), (r <= 1.0).expand(2, -1))
    assert abs(float(iou[0]) - 0.8**3) < 0.01 and float(iou[1]) == 1.0
    # unit boxes [0, 1]^3 and [0.5, 1.5] x [0, 1]^2 in [-2, 2]^3: they share half of each, IoU 1/3
    p = q * 2
    a = ((p >= 0) & (p <= 1)).all(-1)
    b = (p[:, 0] >= 0.5) & (p[:, 0] <= 1.5) & ((p[:, 1:] >= 0) & (p[:, 1:] <= 1)).all(-1)
    assert abs(float(occupancy_iou(a[None], b[None])[0]) - 1 / 3) < 0.01
    # disjoint and both empty
    assert float(occupancy_iou((r <= 0.2)[None], (r > 0.9)[None])[0]) == 0.0
    empty = torch.zeros(1, 10, dtype=torch.bool)
    assert float(occupancy_iou(empty, empty)[0]) == 1.0
    assert math.isclose(float(occupancy_iou(a[None], a[None])[0]), 1.0)


def _slab_with_ridge() -> tuple[torch.Tensor, torch.Tensor]:
    """A thin slab with an exact half turn about x (each point and its image), and the same slab
    with a thin ridge along one long edge (a spine against a blade edge)."""
    g = torch.Generator().manual_seed(0)
    half = (torch.rand(1, 240, 3, generator=g, dtype=torch.float64) - 0.5) * torch.tensor([1.0, 0.2, 0.02], dtype=torch.float64)
    turn = torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))
    slab = torch.cat([half, half @ turn.T], 1)
    ridge = (torch.rand(1, 24, 3, generator=g, dtype=torch.float64) - 0.5) * torch.tensor([1.0, 0.01, 0.06], dtype=torch.float64)
    return slab, torch.cat([slab, ridge + torch.tensor([0.0, 0.1, 0.0], dtype=torch.float64)], 1)


def test_the_latent_of_an_asymmetric_shape_spreads_off_one_axis():
    slab, knife = _slab_with_ridge()
    for seed in range(3):
        torch.manual_seed(seed)
        net = NDFNet().double().eval()
        with torch.no_grad():
            s = latent_singular_values(net.encode(normalize(knife)[0]))[0]
        assert float(s[0]) == 1.0 and float(s[1]) > 0.2
    # the mean-pooled latent of the exactly symmetric slab lies on the axis: the collapse
    torch.manual_seed(0)
    mean_only = NDFNet(NDFConfig(pooling="mean")).double().eval()
    with torch.no_grad():
        z = mean_only.encode(normalize(slab)[0])
        assert float(latent_singular_values(z)[0, 1]) < 1e-6
        assert float(latent_singular_values(mean_only.encode(normalize(knife)[0]))[0, 1]) > 0.2
