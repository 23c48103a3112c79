"""NDF pose transfer: a demo gripper pose is encoded by the descriptors of query points around
the gripper; on a new cloud, the rotation and translation of that query cloud are optimised
from several random starts by Adam on the L1 descriptor distance (with a decreasing noise on
the parameters), and the best start gives the new gripper pose."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from useek.baselines.ndf.model import NDFNet, normalize
from useek.geometry.transforms import make_transform, random_rotations


@dataclass(frozen=True)
class NDFPoseSettings:
    """Optimisation settings. The NDF paper's: 10 starts x 500 query points x 500 iterations."""

    starts: int = 4
    queries: int = 200
    iterations: int = 150
    lr: float = 0.02
    noise: float = 0.02
    box: tuple[float, float, float] = (0.04, 0.08, 0.06)  # query box around the grasp point (m)
    seed: int = 0

    @classmethod
    def original(cls) -> NDFPoseSettings:
        return cls(starts=10, queries=500, iterations=500)


def _so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (S, 3, 3) of axis-angle vectors (S, 3) (Rodrigues)."""
    theta = w.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    k = w / theta
    K = torch.zeros(w.shape[0], 3, 3, dtype=w.dtype)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K = K - K.transpose(1, 2)
    t = theta[..., None]
    return torch.eye(3, dtype=w.dtype) + torch.sin(t) * K + (1 - torch.cos(t)) * (K @ K)


class NDFPoseFinder:
    """Encode one demo (cloud + gripper pose), then find that grasp on new clouds."""

    def __init__(self, model: NDFNet, settings: NDFPoseSettings | None = None) -> None:
        self.model = model.eval()
        self.s = settings or NDFPoseSettings()
        rng = np.random.default_rng(self.s.seed)
        self.local_queries = rng.uniform(-1.0, 1.0, size=(self.s.queries, 3)) * np.asarray(self.s.box)
        self.target: torch.Tensor | None = None

    def _latent(self, cloud: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        P = torch.as_tensor(np.asarray(cloud, dtype=np.float32))[None]
        Pn, centre, scale = normalize(P)
        with torch.no_grad():
            return self.model.encode(Pn), centre[0], scale[0]

    def encode_demo(self, cloud: np.ndarray, gripper_pose: np.ndarray) -> None:
        latent, centre, scale = self._latent(cloud)
        world = self.local_queries @ gripper_pose[:3, :3].T + gripper_pose[:3, 3]
        q = (torch.as_tensor(world, dtype=torch.float32) - centre) / scale
        with torch.no_grad():
            self.target = self.model.descriptors(latent, q[None])[0]

    def find(self, cloud: np.ndarray) -> tuple[np.ndarray, float, float]:
        """``(gripper pose 4x4, final L1 distance, seconds)`` on ``cloud`` (world frame)."""
        if self.target is None:
            raise ValueError("encode_demo first")
        start = time.perf_counter()
        latent, centre, scale = self._latent(cloud)
        S = self.s.starts
        gen = torch.Generator().manual_seed(self.s.seed)
        R0 = torch.as_tensor(random_rotations(S, np.random.default_rng(self.s.seed)), dtype=torch.float32)
        w = torch.zeros(S, 3, requires_grad=True)
        t = (0.1 * torch.randn(S, 3, generator=gen)).requires_grad_(True)  # normalised frame
        opt = torch.optim.Adam([w, t], lr=self.s.lr)
        local = torch.as_tensor(self.local_queries, dtype=torch.float32) / scale
        lat = latent.expand(S, -1, -1)
        for it in range(self.s.iterations):
            R = _so3_exp(w) @ R0
            q = local[None] @ R.transpose(1, 2) + t[:, None, :]
            d = self.model.descriptors(lat, q)
            loss = (d - self.target[None]).abs().mean(dim=(1, 2))
            opt.zero_grad()
            loss.sum().backward()
            opt.step()
            sigma = self.s.noise * (1 - it / self.s.iterations)
            if sigma > 0:
                with torch.no_grad():
                    t.add_(sigma * torch.randn(t.shape, generator=gen))
                    w.add_(sigma * torch.randn(w.shape, generator=gen))
        with torch.no_grad():
            R = _so3_exp(w) @ R0
            q = local[None] @ R.transpose(1, 2) + t[:, None, :]
            final = (self.model.descriptors(lat, q) - self.target[None]).abs().mean(dim=(1, 2))
            best = int(final.argmin())
            pose = make_transform(R[best].double().numpy(), (t[best] * scale[0] + centre[0]).double().numpy())
        return pose, float(final[best]), time.perf_counter() - start


__all__ = ["NDFPoseFinder", "NDFPoseSettings"]
