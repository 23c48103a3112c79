"""NDF pose transfer: a demo pose is encoded by the descriptors of a cloud of query points
rigidly attached to it (around the gripper for a grasp); on a new cloud, the rotation and
translation of that query cloud are optimised from several random starts by Adam on the L1
descriptor distance (with a decreasing noise on the parameters), and the best start gives the
new pose."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from useek.checks import check_fields
from useek.baselines.ndf.model import NDFNet, layer_balanced_distance, normalize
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

    def __post_init__(self) -> None:
        check_fields(self)
        if min(self.starts, self.queries, self.iterations) < 1:
            raise ValueError(f"starts, queries and iterations must be >= 1, got {self.starts}, {self.queries}, {self.iterations}")
        if len(self.box) != 3 or min(self.box) <= 0:
            raise ValueError(f"box: expected three positive half-extents (m), got {self.box}")

    @classmethod
    def original(cls) -> NDFPoseSettings:
        return cls(starts=10, queries=500, iterations=500)

    @classmethod
    def from_values(cls, values: tuple[float, ...] | None) -> NDFPoseSettings:
        """Settings from ``(starts, queries, iterations)`` or ``(starts, queries, iterations,
        box_x, box_y, box_z)`` (the box's half-extents in metres, in the gripper frame); the
        defaults when None."""
        if values is None:
            return cls()
        if len(values) not in (3, 6):
            raise ValueError(f"NDF settings: expected STARTS,QUERIES,ITERATIONS[,BOX_X,BOX_Y,BOX_Z], got {len(values)} values")
        box = {"box": tuple(float(v) for v in values[3:])} if len(values) == 6 else {}
        return cls(*values[:3], **box)


def _so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (S, 3, 3) of axis-angle vectors (S, 3) (Rodrigues)."""
    theta = w.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    k = w / theta
    K = torch.zeros(w.shape[0], 3, 3, dtype=w.dtype)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K = K - K.transpose(1, 2)
    t = theta[..., None]
    return torch.eye(3, dtype=w.dtype) + torch.sin(t) * K + (1 - torch.cos(t)) * (K @ K)


@dataclass(frozen=True)
class QueryCloud:
    """A pose encoded by NDF descriptors: query points fixed in a reference frame (``local``,
    metres) and their descriptors on the demo cloud when that frame sits at ``reference``."""

    reference: np.ndarray
    local: np.ndarray
    target: torch.Tensor


class NDFPoseFinder:
    """Encode poses on one demo cloud as query clouds, then find them on new clouds.

    Two query clouds are used in manipulation: a box around the demo gripper (the pick, as in
    NDF) and points of the demo object itself around its centroid (the object's pose, from which
    the place is computed: the target is a pose of the object, not of a rack)."""

    def __init__(self, model: NDFNet, settings: NDFPoseSettings | None = None, n_points: int | None = None) -> None:
        """``n_points``: every cloud is brought to this many points (farthest point sampling,
        deterministic; see :func:`~useek.geometry.sampling.resample_cloud`) before it is encoded,
        as the network was trained (an NDF run's ``n_points``): the encoder's neighbourhood
        features depend on the point density. None encodes clouds as given.

        Raises:
            ValueError: ``n_points`` is not above the encoder's neighbourhood size.
        """
        self.model = model.eval()
        self.s = settings or NDFPoseSettings()
        if n_points is not None and n_points <= model.config.neighbours:
            raise ValueError(f"n_points must exceed the encoder's {model.config.neighbours} neighbours, got {n_points}")
        self.n_points = n_points
        self._box = np.random.default_rng(self.s.seed).uniform(-1.0, 1.0, size=(self.s.queries, 3)) * np.asarray(self.s.box)

    @classmethod
    def from_run(cls, run, settings: NDFPoseSettings | None = None, category: str | None = None, resample: bool = False) -> NDFPoseFinder:
        """The finder of an NDF run (``useek ndf train --out``): its network, clouds encoded as
        observed, or with ``resample`` brought to the run's training size (``n_points``) first
        (opt-in: in the simulator it grasped fewer knives, docs/results/ndf/README.md)."""
        from useek.baselines.ndf.training import load_ndf

        net, config = load_ndf(run, category)
        return cls(net, settings, n_points=int(config["n_points"]) if resample else None)

    def _latent(self, cloud: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        cloud = np.asarray(cloud, dtype=np.float32)
        if self.n_points is not None:
            from useek.geometry.sampling import resample_cloud

            cloud = cloud[resample_cloud(cloud, self.n_points)]
        P = torch.as_tensor(cloud)[None]
        Pn, centre, scale = normalize(P, self.model.config.radius)
        with torch.no_grad():
            return self.model.encode(Pn), centre[0], scale[0]

    def encode(self, cloud: np.ndarray, reference: np.ndarray, local: np.ndarray) -> QueryCloud:
        """Descriptors on ``cloud`` of the points ``local`` placed by the 4x4 pose ``reference``."""
        target = self._descriptors_at(self._latent(cloud), np.asarray(local, dtype=np.float64), np.asarray(reference, dtype=np.float64)[None])[0]
        return QueryCloud(np.asarray(reference, dtype=np.float64), np.asarray(local, dtype=np.float64), target)

    def encode_gripper(self, cloud: np.ndarray, gripper_pose: np.ndarray) -> QueryCloud:
        """The demo grasp: ``settings.queries`` points uniform in ``settings.box`` about the gripper."""
        return self.encode(cloud, gripper_pose, self._box)

    def encode_object(self, cloud: np.ndarray) -> QueryCloud:
        """The demo object's pose: ``settings.queries`` of its points (a seeded subset, without
        replacement when there are enough), relative to its centroid."""
        P = np.asarray(cloud, dtype=np.float64)
        rng = np.random.default_rng(self.s.seed)
        pick = rng.choice(len(P), size=self.s.queries, replace=len(P) < self.s.queries)
        centroid = P.mean(axis=0)
        return self.encode(cloud, make_transform(None, centroid), P[pick] - centroid)

    def distance(self, cloud: np.ndarray, query: QueryCloud, pose: np.ndarray) -> float:
        """Mean L1 descriptor distance of ``query`` with its reference frame at ``pose`` on ``cloud``
        (0 at the demo pose on the demo cloud, and at ``T @ reference`` on the demo cloud moved by T)."""
        return float(self.distances(cloud, query, np.asarray(pose)[None])[0])

    def distances(self, cloud: np.ndarray, query: QueryCloud, poses: np.ndarray, layer_balanced: bool = False) -> np.ndarray:
        """:meth:`distance` at each of ``poses`` (P, 4, 4), with ``cloud`` encoded once. With
        ``layer_balanced``, every decoder layer of the descriptor weighs the same
        (:func:`~useek.baselines.ndf.model.layer_balanced_distance`; a diagnostic, not the method).

        Raises:
            ValueError: ``poses`` is not a finite (P, 4, 4) array.
        """
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4) or not np.isfinite(poses).all():
            raise ValueError(f"poses: expected finite (P, 4, 4) poses, got shape {poses.shape}")
        moved = self._descriptors_at(self._latent(cloud), query.local, poses)
        if layer_balanced:
            return layer_balanced_distance(moved, query.target, self.model.config.decoder).double().numpy()
        return (moved - query.target[None]).abs().mean(dim=(1, 2)).double().numpy()

    def _descriptors_at(self, encoded: tuple[torch.Tensor, torch.Tensor, torch.Tensor], local: np.ndarray, poses: np.ndarray) -> torch.Tensor:
        """Descriptors (P, M, D) of the points ``local`` (M, 3) placed by each of ``poses``
        (P, 4, 4), on a cloud encoded by :meth:`_latent`."""
        latent, centre, scale = encoded
        world = np.einsum("qj,pij->pqi", local, poses[:, :3, :3]) + poses[:, None, :3, 3]
        q = (torch.as_tensor(world, dtype=torch.float32) - centre) / scale
        with torch.no_grad():
            return self.model.descriptors(latent.expand(len(poses), -1, -1), q)

    def find(self, cloud: np.ndarray, query: QueryCloud, around: np.ndarray | None = None) -> tuple[np.ndarray, float, float]:
        """``(pose of the query's reference frame on cloud (world, 4x4), final L1 distance,
        seconds)``: Adam from ``settings.starts`` random rotations near the cloud's centroid, with
        a decreasing parameter noise; the start with the lowest distance wins. With ``around`` (a
        4x4 pose), every start begins there instead: a local refinement, which says whether a
        pose sits in a basin of the descriptor distance (a diagnostic, not the method)."""
        start = time.perf_counter()
        latent, centre, scale = self._latent(cloud)
        S = self.s.starts
        gen = torch.Generator().manual_seed(self.s.seed)
        if around is None:
            R0 = torch.as_tensor(random_rotations(S, np.random.default_rng(self.s.seed)), dtype=torch.float32)
            t0 = 0.1 * torch.randn(S, 3, generator=gen)  # normalised frame
        else:
            around = np.asarray(around, dtype=np.float64)
            if around.shape != (4, 4) or not np.isfinite(around).all():
                raise ValueError(f"around: expected a finite 4x4 pose, got shape {around.shape}")
            R0 = torch.as_tensor(around[:3, :3], dtype=torch.float32).expand(S, 3, 3).clone()
            t0 = ((torch.as_tensor(around[:3, 3], dtype=torch.float32) - centre[0]) / scale[0]).expand(S, 3).clone()
        w = torch.zeros(S, 3, requires_grad=True)
        t = t0.requires_grad_(True)
        opt = torch.optim.Adam([w, t], lr=self.s.lr)
        local = torch.as_tensor(query.local, dtype=torch.float32) / scale
        target = query.target[None]
        lat = latent.expand(S, -1, -1)
        for it in range(self.s.iterations):
            R = _so3_exp(w) @ R0
            q = local[None] @ R.transpose(1, 2) + t[:, None, :]
            loss = (self.model.descriptors(lat, q) - target).abs().mean(dim=(1, 2))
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
            final = (self.model.descriptors(lat, q) - target).abs().mean(dim=(1, 2))
            best = int(final.argmin())
            pose = make_transform(R[best].double().numpy(), (t[best] * scale[0] + centre[0]).double().numpy())
        return pose, float(final[best]), time.perf_counter() - start


__all__ = ["NDFPoseFinder", "NDFPoseSettings", "QueryCloud"]
