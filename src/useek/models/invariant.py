"""The student: an exactly SE(3)-invariant point network in the spirit of SPRIN, lean enough for CPU.

``InvariantNet(points (B, N, 3)) -> logits (B, N, K)``; ``encode`` gives the per-point features
(B, N, C) and a global feature (B, G) for heads built on the encoder (e.g. "Skeleton Merger with
an invariant encoder"). Configs: :class:`InvariantNetConfig` (CPU default, 2048 -> 256 -> 64),
``.fast()`` (2048 -> 128 -> 32, ~30% faster), ``InvariantNetConfig.original_size()`` (about the
original SPRIN student: ~29 M parameters, ~10 GFLOP per 2048-point cloud, for a GPU) and
``.tiny()`` (tests).

Why the output is invariant
---------------------------
The network never sees a coordinate. Each cloud is centred on its centroid and divided by its
largest point norm (the project's unit-sphere frame), which removes translation and scale and
leaves a cloud known up to a rotation about the origin. Everything the layers consume is a
function of distances, angles and signed volumes:

* neighbour structure (FPS centres, k nearest neighbours, nearest centres for interpolation) is
  chosen from pairwise distances, so the index sets are the same for a cloud in any pose (up to
  exact distance ties; ties between coincident points are harmless, as those points carry
  identical features);
* per (query ``s``, neighbour ``r``), with ``m`` the mean of the neighbours of ``s`` and ``o`` the
  origin, the kernel input holds SPRIN's 8 scalars (cos of the angle s-o-r, ``|r|``,
  ``|m - r|``, ``|r - s|``, ``|s - m|``, the three cosines of the triangle (s, r, m)) plus ``|s|``,
  ``|m|``, cos(r - s, s) and cos(m - s, s) (12; the local lengths divided by a neighbourhood
  scale). ``|s|, |r|, |m|, |r-s|, |s-m|, |m-r|`` are the six edges of the tetrahedron
  (o, s, r, m), which fixes it up to a rotation *or a reflection*. (Besides, a Linear layer on
  12 inputs trains several times faster on MKL than on 8-11: its weight-gradient GEMM is slow
  for narrow odd widths.)
* ``chiral=True`` (default) adds the normalised signed volume ``det[s, r-s, m-s] / (|s||r-s||m-s|)``,
  a pseudo-scalar: unchanged by rotations, negated by reflections. Without it the network is
  O(3)-invariant, like SPRIN, and cannot tell a left wingtip from a right one on a
  mirror-symmetric shape; teacher labels are consistently handed, so the student should be too;
* the signed volume vanishes where ``s, r, m`` are coplanar with the origin, e.g. in an all-point
  convolution, whose neighbourhood mean is the centroid. Convolutions can therefore have learned
  *anchors* (``InvariantConvConfig.anchors``): points ``a_j = sum_i softmax_i(w_j . f_i) x_i``
  (attention-weighted means with invariant weights, so they move with the cloud) adding
  cos(s, a_j), cos(r, a_j) and det[s, r, a_j] per pair. The default uses two in its all-point
  convolution on the coarsest level: on procedural airplanes they took the wingtip channels from
  chance level (argmax on the wrong wingtip half of the time) to mostly right;
* interpolation weights (inverse distances), layer norms and max/mean pooling are invariant too.

Numerical choices
-----------------
* Geometry (normalisation, FPS, distances, pair scalars) runs in float64 (``geometry_dtype``), the
  layers in the parameters' dtype. With a float64 model and input the output is invariant to
  ~1e-12. Float32 input carries its own rounding (a rotated float32 cloud is a slightly
  different cloud, ~1e-7 relative), which moves float32 logits by ~1e-5 at most (measured over
  72 clouds x 20 poses: median 3e-6, max 1.1e-5).
* Near-ties: two candidate neighbours equidistant to ~1e-7 can swap under that rounding. Hard
  k-NN then moves the output by one neighbour's share (1e-2 measured), so neighbourhoods are
  tapered: a k-NN convolution weights neighbour ``j`` by ``clip((D - d_j) / (taper D), 0, 1)``,
  ``D`` the distance to the first point left out (``taper`` = 0.25; the mean ``m`` uses the
  same weights), and interpolation weights the 3 nearest coarse points by ``taper_weight / d``
  against the 4th. A swap at the edge then involves two weights of ~0. FPS choices are not
  tapered (near-ties there were not observed); exactly symmetric inputs such as lattices have
  exact FPS ties, which no pose-independent rule can break.
* Softened norms ``sqrt(|v|^2 + e^2)`` everywhere in the pair scalars: a cosine of a vector much
  shorter than ``e`` goes to 0 continuously instead of amplifying rounding noise (the
  neighbourhood mean ``m`` can come arbitrarily close to ``s``). ``e`` = ``eps`` = 1e-3 for
  vectors from the centroid, ``local_eps`` = 0.05 of the neighbourhood scale for local ones.
  With it, degenerate inputs are safe in the forward and the backward pass: a point at the
  centroid, ``r == s``, duplicated points, ``m == s``, an all-identical or collinear cloud and
  ``N`` below any ``k`` or centre count (clamped to what exists) give finite values and
  gradients (also with respect to the points).
* Dot products come from squared edge lengths (law of cosines), exact enough in float64, and
  ``r == s`` gives exactly zero. Local lengths are divided by ``sqrt(k / N_source)``, about the
  k-NN radius of ``N_source`` points on a surface in the unit sphere, so kernel inputs are O(1).

Architecture
------------
A U-Net over FPS levels (default ``N -> 256 -> 64``). Features come from low-rank continuous
convolutions (SPRIN's sparse SO(3) convolution): for query ``s`` with neighbours ``r``,
``out_s = ReLU(LN(W vec(sum_r w_r kernel(g_sr) (outer) f_r)))`` where ``kernel`` is a small MLP
from the pair scalars ``g_sr`` to ``rank`` weights and ``w_r`` the normalised tapered neighbour
weights (1/k for an all-point convolution); optionally ``glob`` extra channels, the max
over the level of a linear map of the output (SPRIN's global information propagation). A level
has a "down" convolution (its centres gathering the previous level's points and features) and
in-level convolutions (``neighbors=0``: all points of the level). The decoder goes back up level
by level: 3-NN inverse-distance interpolation of the coarse features, the finer level's skip
features and, optionally, an "up" convolution (each fine point convolving its nearest coarse
centres: a learned, geometry-aware interpolation) are concatenated and mixed by a unit MLP
(Linear + LayerNorm + ReLU), then in-level convolutions. A per-point MLP head gives K logits.
Input point features are the invariant scalars ``[1, |p|]``; the first kernel sees the geometry.

Normalisation is LayerNorm over channels, per point: nothing depends on the batch, so a batch of
one trains, a batched forward equals per-cloud forwards, and DDP gradients equal single-process
ones. Deterministic: no dropout, no random neighbour subsets (SPRIN draws a random half of the 64
nearest; here the k nearest), FPS starts at the point farthest from the centroid.

Cost on CPU
-----------
The CPU default avoids any N x N neighbour search: input points only meet the 256 level-1
centres (the FPS distance rows give the level-1 k-NN; each input point's 4 nearest centres serve
both the interpolation and the 3-neighbour up convolution, with the 4th as the taper's edge;
``torch.topk`` is about 3x faster for k <= 4 than for k >= 5).
FPS runs in numpy on CPU (a torch loop pays several microseconds per operation, ~10x the
arithmetic) and in torch elsewhere, with the rule of
:func:`useek.geometry.sampling.farthest_point_sampling_torch`; 2048 -> 256 takes ~4-5 ms, about
a tenth of an inference. See ``benchmarks/student_network_speed.py`` for measured numbers.

Neighbour structure comes from :meth:`InvariantNet.compute_indices` as an
:class:`InvariantIndices`. It depends only on the shape of a cloud, so a data loader can compute
it once per shape (``B = 1``), :meth:`InvariantIndices.cat` it into batches and pass it to
``forward`` for any pose of that shape.

Train and run the network at the same number of points: centre counts are absolute, so a
1024-point cloud puts twice as many input points in each level-1 neighbourhood as a 2048-point one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from useek.models.config import check_config_keys
from useek.models.indices import BatchedIndices

__all__ = [
    "InvariantConvConfig",
    "InvariantIndices",
    "InvariantLevelConfig",
    "InvariantNet",
    "InvariantNetConfig",
    "InvariantUpConfig",
    "compute_invariant_indices",
    "farthest_point_sampling_rows",
    "neighbor_weights",
    "normalize_clouds",
    "pair_invariants",
]

INTERP_NEIGHBORS = 3


# ----------------------------------------------------------------------------------------------
# Configs
# ----------------------------------------------------------------------------------------------


def _int(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) and not (
        isinstance(value, float) and value.is_integer()
    ):
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    out = int(value)
    if out < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {out}")
    return out


def _widths(values: Any, name: str, allow_empty: bool = True) -> tuple[int, ...]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise ValueError(f"{name}: expected a sequence of integers, got {values!r}")
    out = tuple(_int(v, f"{name} entry", 1) for v in values)
    if not out and not allow_empty:
        raise ValueError(f"{name}: needs at least one width")
    return out


@dataclass(frozen=True)
class InvariantConvConfig:
    """One low-rank continuous convolution.

    Attributes:
        out: output channels (before the ``glob`` channels).
        neighbors: neighbours per query point, weighted with a taper that reaches 0 at the
            next-nearest point (see ``InvariantNetConfig.taper``); when the source level has no
            more points than this, all of them, untapered. 0 means every point of the source
            level (for small, coarse levels).
        rank: kernel outputs per pair (the rank M of the factorised kernel).
        hidden: hidden widths of the kernel MLP (Linear + ReLU each; its inputs are bounded O(1)
            scalars, so no normalisation).
        in_proj: if > 0, project the source features to this width (one Linear) before
            gathering them; cheap when many queries share few sources (up-convolutions).
        glob: if > 0, append this many channels: the max over the level's points of a Linear map
            of the output, broadcast to every point.
        anchors: if > 0, this many anchor points ``a_j = sum_i softmax_i(w_j . f_i) x_i`` over
            the source level (attention-weighted means with invariant weights, so they move with
            the cloud), and per pair ``cos(s, a_j)``, ``cos(r, a_j)`` and, when the network is
            chiral, ``det[s, r, a_j] / (|s||r||a_j|)`` join the kernel input. This gives
            all-point convolutions (whose neighbourhood mean is the centroid, where the
            triangle's signed volume vanishes) a learned, chiral reference.
    """

    out: int
    neighbors: int = 16
    rank: int = 8
    hidden: tuple[int, ...] = (32,)
    in_proj: int = 0
    glob: int = 0
    anchors: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", _int(self.out, "out", 1))
        object.__setattr__(self, "neighbors", _int(self.neighbors, "neighbors", 0))
        object.__setattr__(self, "rank", _int(self.rank, "rank", 1))
        object.__setattr__(self, "hidden", _widths(self.hidden, "hidden"))
        object.__setattr__(self, "in_proj", _int(self.in_proj, "in_proj", 0))
        object.__setattr__(self, "glob", _int(self.glob, "glob", 0))
        object.__setattr__(self, "anchors", _int(self.anchors, "anchors", 0))

    @property
    def out_channels(self) -> int:
        return self.out + self.glob

    @property
    def span(self) -> int:
        """Sorted nearest points this convolution reads: its neighbours and the first point
        outside them (the taper's boundary); 0 means all."""
        return self.neighbors + 1 if self.neighbors else 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "out": self.out,
            "neighbors": self.neighbors,
            "rank": self.rank,
            "hidden": list(self.hidden),
            "in_proj": self.in_proj,
            "glob": self.glob,
            "anchors": self.anchors,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> InvariantConvConfig:
        return cls(**check_config_keys(cls, data))


def _conv(value: Any) -> InvariantConvConfig:
    return value if isinstance(value, InvariantConvConfig) else InvariantConvConfig.from_dict(value)


def _convs(values: Any, name: str) -> tuple[InvariantConvConfig, ...]:
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, Sequence):
        raise ValueError(f"{name}: expected a sequence of convolution configs, got {values!r}")
    return tuple(_conv(v) for v in values)


@dataclass(frozen=True)
class InvariantLevelConfig:
    """One level down: ``centres`` FPS centres of the previous level.

    Attributes:
        centres: FPS centres (clamped to the previous level's point count).
        down: the convolution from the previous level's points to the centres.
        convs: in-level convolutions among the centres, applied in order.
    """

    centres: int
    down: InvariantConvConfig
    convs: tuple[InvariantConvConfig, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "centres", _int(self.centres, "centres", 1))
        object.__setattr__(self, "down", _conv(self.down))
        object.__setattr__(self, "convs", _convs(self.convs, "convs"))
        if self.down.neighbors == 0:
            raise ValueError("a level's down convolution needs neighbors > 0")

    @property
    def out_channels(self) -> int:
        return (self.convs[-1] if self.convs else self.down).out_channels

    def to_dict(self) -> dict[str, Any]:
        return {"centres": self.centres, "down": self.down.to_dict(), "convs": [c.to_dict() for c in self.convs]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> InvariantLevelConfig:
        return cls(**check_config_keys(cls, data))


@dataclass(frozen=True)
class InvariantUpConfig:
    """One decoder step, from a level to the next finer one.

    The fine points get ``[3-NN interpolation of the coarse features, the fine skip features,
    up-convolution output (if ``conv``)]``, mixed by the unit MLP ``mlp`` (at least one width),
    then the in-level convolutions ``convs`` among the fine points.
    """

    mlp: tuple[int, ...]
    conv: InvariantConvConfig | None = None
    convs: tuple[InvariantConvConfig, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "mlp", _widths(self.mlp, "mlp", allow_empty=False))
        object.__setattr__(self, "conv", None if self.conv is None else _conv(self.conv))
        object.__setattr__(self, "convs", _convs(self.convs, "convs"))
        if self.conv is not None and self.conv.neighbors == 0:
            raise ValueError("an up convolution needs neighbors > 0")

    @property
    def out_channels(self) -> int:
        return self.convs[-1].out_channels if self.convs else self.mlp[-1]

    def to_dict(self) -> dict[str, Any]:
        return {
            "mlp": list(self.mlp),
            "conv": None if self.conv is None else self.conv.to_dict(),
            "convs": [c.to_dict() for c in self.convs],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> InvariantUpConfig:
        return cls(**check_config_keys(cls, data))


def _default_levels() -> tuple[InvariantLevelConfig, ...]:
    C = InvariantConvConfig
    return (
        InvariantLevelConfig(256, C(64, neighbors=32, rank=32, hidden=(64,)), (C(96, 16, 8, (32,), glob=16),)),
        InvariantLevelConfig(
            64, C(128, neighbors=32, rank=8, hidden=(64,)), (C(128, 0, 8, (32,), glob=32, anchors=2),)
        ),
    )


def _default_ups() -> tuple[InvariantUpConfig, ...]:
    return (
        InvariantUpConfig(mlp=(128,)),
        InvariantUpConfig(mlp=(64,), conv=InvariantConvConfig(64, neighbors=3, rank=8, hidden=(32,), in_proj=32)),
    )


@dataclass(frozen=True)
class InvariantNetConfig:
    """Architecture of :class:`InvariantNet` (JSON round trip through ``to_dict``/``from_dict``).

    Attributes:
        num_keypoints: K, the logit channels.
        input_convs: in-level convolutions at full resolution (each needs an N x N neighbour
            search: affordable on a GPU, avoided by the CPU default).
        levels: the FPS levels, finest first; centre counts must decrease.
        ups: one decoder step per level, deepest first (``ups[-1]`` lands on the input points).
        head: hidden widths of the per-point head before the K logits.
        chiral: add the signed-volume pseudo-scalar (SE(3)- rather than O(3)-invariance).
        eps: softening length (unit-sphere units) of vectors from the centroid: norms become
            ``sqrt(|v|^2 + eps^2)``, so cosines of vectors much shorter than ``eps`` go to 0.
        local_eps: the same for local vectors (``r - s``, ``m - s``, ``m - r``), as a fraction
            of the neighbourhood scale.
        taper: width of the neighbour weight ramp, as a fraction of the distance ``D`` to the
            first point outside a k-NN neighbourhood: weights are ``clip((D - d) / (taper D))``,
            so that neighbour sets switching at near-ties change the output continuously.
        geometry_dtype: ``"float64"`` or ``"float32"`` for normalisation, FPS, distances and pair
            scalars.
        num_points: cloud size the network is meant for (informational; any N >= 1 runs).
    """

    num_keypoints: int = 10
    input_convs: tuple[InvariantConvConfig, ...] = ()
    levels: tuple[InvariantLevelConfig, ...] = field(default_factory=_default_levels)
    ups: tuple[InvariantUpConfig, ...] = field(default_factory=_default_ups)
    head: tuple[int, ...] = (64,)
    chiral: bool = True
    eps: float = 1e-3
    local_eps: float = 0.05
    taper: float = 0.25
    geometry_dtype: str = "float64"
    num_points: int = 2048

    def __post_init__(self) -> None:
        object.__setattr__(self, "num_keypoints", _int(self.num_keypoints, "num_keypoints", 1))
        object.__setattr__(self, "input_convs", _convs(self.input_convs, "input_convs"))
        if isinstance(self.levels, (str, bytes, Mapping)) or not isinstance(self.levels, Sequence):
            raise ValueError(f"levels: expected a sequence, got {self.levels!r}")
        levels = tuple(
            lv if isinstance(lv, InvariantLevelConfig) else InvariantLevelConfig.from_dict(lv) for lv in self.levels
        )
        if isinstance(self.ups, (str, bytes, Mapping)) or not isinstance(self.ups, Sequence):
            raise ValueError(f"ups: expected a sequence, got {self.ups!r}")
        ups = tuple(u if isinstance(u, InvariantUpConfig) else InvariantUpConfig.from_dict(u) for u in self.ups)
        object.__setattr__(self, "levels", levels)
        object.__setattr__(self, "ups", ups)
        object.__setattr__(self, "head", _widths(self.head, "head"))
        if not isinstance(self.chiral, (bool, np.bool_)):
            raise ValueError(f"chiral: expected a bool, got {self.chiral!r}")
        object.__setattr__(self, "chiral", bool(self.chiral))
        eps = float(self.eps)
        if not (0.0 < eps < 0.1):
            raise ValueError(f"eps must be in (0, 0.1), got {self.eps}")
        object.__setattr__(self, "eps", eps)
        local_eps = float(self.local_eps)
        if not (0.0 < local_eps < 1.0):
            raise ValueError(f"local_eps must be in (0, 1), got {self.local_eps}")
        object.__setattr__(self, "local_eps", local_eps)
        taper = float(self.taper)
        if not (0.0 < taper <= 1.0):
            raise ValueError(f"taper must be in (0, 1], got {self.taper}")
        object.__setattr__(self, "taper", taper)
        if self.geometry_dtype not in ("float64", "float32"):
            raise ValueError(f"geometry_dtype must be 'float64' or 'float32', got {self.geometry_dtype!r}")
        object.__setattr__(self, "num_points", _int(self.num_points, "num_points", 1))
        if not levels:
            raise ValueError("InvariantNetConfig needs at least one level")
        counts = [lv.centres for lv in levels]
        if any(b >= a for a, b in zip(counts, counts[1:])):
            raise ValueError(f"centre counts must strictly decrease, got {counts}")
        if len(ups) != len(levels):
            raise ValueError(f"need one ups entry per level ({len(levels)}), got {len(ups)}")

    @property
    def num_geometric_features(self) -> int:
        return 13 if self.chiral else 12

    @property
    def point_channels(self) -> int:
        """Width of the per-point features returned by ``encode``."""
        return self.ups[-1].out_channels

    @property
    def global_channels(self) -> int:
        """Width of the global feature (max and mean over the coarsest level)."""
        return 2 * self.levels[-1].out_channels

    @classmethod
    def cpu_default(cls, num_keypoints: int = 10) -> InvariantNetConfig:
        """The CPU default (same as ``InvariantNetConfig(num_keypoints=...)``)."""
        return cls(num_keypoints=num_keypoints)

    @classmethod
    def fast(cls, num_keypoints: int = 10) -> InvariantNetConfig:
        """The default with SPRIN's level sizes, N -> 128 -> 32: about 30% less inference time on
        CPU and half the training step; in one procedural-airplane run it ended slightly below
        the default (argmax on a positive for 88% vs 93% of test channels)."""
        d = cls(num_keypoints=num_keypoints)
        lv1, lv2 = d.levels
        return cls(
            num_keypoints=num_keypoints,
            levels=(
                InvariantLevelConfig(128, lv1.down, lv1.convs),
                InvariantLevelConfig(32, lv2.down, lv2.convs),
            ),
        )

    @classmethod
    def tiny(cls, num_keypoints: int = 4) -> InvariantNetConfig:
        """A very small network for tests and smoke runs (N -> 64 -> 16)."""
        C = InvariantConvConfig
        return cls(
            num_keypoints=num_keypoints,
            levels=(
                InvariantLevelConfig(64, C(32, neighbors=16, rank=16, hidden=(32,))),
                InvariantLevelConfig(
                    16, C(48, neighbors=16, rank=4, hidden=(16,)), (C(48, 0, 4, (16,), glob=16, anchors=2),)
                ),
            ),
            ups=(
                InvariantUpConfig(mlp=(48,)),
                InvariantUpConfig(mlp=(32,), conv=C(32, neighbors=3, rank=4, hidden=(16,), in_proj=16)),
            ),
            head=(32,),
            num_points=512,
        )

    @classmethod
    def original_size(cls, num_keypoints: int = 10) -> InvariantNetConfig:
        """Approximately the original SPRIN segmentation student (for a GPU).

        2048 -> 128 -> 32 points, two full-resolution convolutions on 32 nearest neighbours
        before and after the hierarchy (SPRIN: a random half of the 64 nearest), wide low-rank
        kernels, all-pairs convolutions on the 32 coarsest centres; about 28 M parameters and 9 GFLOP per
        2048-point cloud (matrix products only; see ``benchmarks/student_network_speed.py``).
        """
        C = InvariantConvConfig
        return cls(
            num_keypoints=num_keypoints,
            input_convs=(
                C(32, neighbors=32, rank=32, hidden=(80,), glob=8),
                C(48, neighbors=32, rank=32, hidden=(80,), glob=16),
            ),
            levels=(
                InvariantLevelConfig(
                    128,
                    C(128, neighbors=32, rank=64, hidden=(100,)),
                    (C(128, 32, 64, (140,), glob=16), C(144, 32, 72, (180,), glob=16)),
                ),
                InvariantLevelConfig(
                    32,
                    C(256, neighbors=32, rank=128, hidden=(240,)),
                    (C(256, 0, 128, (240,), anchors=2), C(256, 0, 128, (240,), glob=32, anchors=2)),
                ),
            ),
            ups=(
                InvariantUpConfig(
                    mlp=(256,),
                    conv=C(128, neighbors=16, rank=32, hidden=(128,)),
                    convs=(C(128, 32, 64, (128,), glob=32),),
                ),
                InvariantUpConfig(
                    mlp=(64,),
                    conv=C(48, neighbors=32, rank=32, hidden=(80,)),
                    convs=(C(48, 32, 32, (80,), glob=16), C(64, 32, 32, (80,), glob=16)),
                ),
            ),
            head=(128, 256),
            num_points=2048,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "num_keypoints": self.num_keypoints,
            "input_convs": [c.to_dict() for c in self.input_convs],
            "levels": [lv.to_dict() for lv in self.levels],
            "ups": [u.to_dict() for u in self.ups],
            "head": list(self.head),
            "chiral": self.chiral,
            "eps": self.eps,
            "local_eps": self.local_eps,
            "taper": self.taper,
            "geometry_dtype": self.geometry_dtype,
            "num_points": self.num_points,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> InvariantNetConfig:
        return cls(**check_config_keys(cls, data))


# ----------------------------------------------------------------------------------------------
# Geometry (no learnable parameters)
# ----------------------------------------------------------------------------------------------


def normalize_clouds(points: Tensor, dtype: torch.dtype = torch.float64, eps: float = 1e-12) -> Tensor:
    """Centre (B, N, 3) clouds on their centroids and divide by their largest point norm.

    A cloud of identical points becomes all zeros. Differentiable, with finite gradients.
    """
    P = points.to(dtype)
    X = P - P.mean(dim=1, keepdim=True)
    sq = (X * X).sum(-1)
    scale = sq.max(dim=1, keepdim=True).values.clamp_min(eps * eps).sqrt()
    return X / scale.unsqueeze(-1)


def _fps_numpy(X: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    B, N, _ = X.shape
    c = X - X.mean(axis=1, keepdims=True)
    first = (c * c).sum(-1).argmax(axis=1)
    chosen = np.empty((B, m), dtype=np.int64)
    rows = np.empty((B, m, N), dtype=X.dtype)
    for b in range(B):  # one cloud at a time: contiguous rows, no fancy indexing in the loop
        P = np.ascontiguousarray(X[b])
        sq = (P * P).sum(-1)
        P2 = -2.0 * P
        nearest = np.full(N, np.inf, dtype=X.dtype)
        cur = int(first[b])
        for i in range(m):
            chosen[b, i] = cur
            d = rows[b, i]
            # |x - c|^2 = |x|^2 - 2 x.c + |c|^2: one matrix-vector product and two additions
            # (fewer numpy calls than the component-wise difference; exact enough in float64)
            np.dot(P2, P[cur], out=d)
            d += sq
            d += sq[cur]
            np.minimum(nearest, d, out=nearest)
            cur = int(nearest.argmax())
    return chosen, rows


def _fps_torch(X: Tensor, m: int) -> tuple[Tensor, Tensor]:
    B, N, _ = X.shape
    planar = X.transpose(1, 2).contiguous()
    x, y, z = planar[:, 0], planar[:, 1], planar[:, 2]
    c = X - X.mean(dim=1, keepdim=True)
    current = (c * c).sum(-1).argmax(dim=1)
    chosen = torch.empty(B, m, dtype=torch.long, device=X.device)
    rows = torch.empty(B, m, N, dtype=X.dtype, device=X.device)
    nearest = torch.full((B, N), float("inf"), dtype=X.dtype, device=X.device)
    batch = torch.arange(B, device=X.device)
    for i in range(m):
        chosen[:, i] = current
        dx = x - x[batch, current].unsqueeze(1)
        dy = y - y[batch, current].unsqueeze(1)
        dz = z - z[batch, current].unsqueeze(1)
        d = dx * dx + dy * dy + dz * dz
        rows[:, i] = d
        nearest = torch.minimum(nearest, d)
        current = nearest.argmax(dim=1)
    return chosen, rows


def farthest_point_sampling_rows(points: Tensor, m: int) -> tuple[Tensor, Tensor]:
    """Deterministic FPS of (B, N, 3) clouds; returns ``(indices (B, m), sq_dists (B, m, N))``.

    Same rule as :func:`useek.geometry.sampling.farthest_point_sampling_torch` (first the point
    farthest from the centroid, then the point farthest from the chosen ones, lowest index on
    ties), but it also returns the squared distance from every chosen point to every point, which
    the network reuses for its neighbour searches. CPU tensors run a numpy loop (about 1 us per
    operation instead of several for torch); other devices a torch loop. No autograd.
    ``m`` is clamped to N.
    """
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points: expected shape (B, N, 3), got {tuple(points.shape)}")
    m = min(int(m), points.shape[1])
    if m < 1:
        raise ValueError(f"FPS needs at least one sample and one point, got m={m}, N={points.shape[1]}")
    with torch.no_grad():
        X = points.detach()
        if X.device.type == "cpu":
            idx, rows = _fps_numpy(X.numpy(), m)
            return torch.from_numpy(idx), torch.from_numpy(rows)
        return _fps_torch(X, m)


def _square_distances(a: Tensor, b: Tensor) -> Tensor:
    """(B, M, N) squared distances, ``|a|^2 + |b|^2 - 2 a.b`` clamped at 0 (use float64)."""
    d = torch.baddbmm((a * a).sum(-1, keepdim=True), a, b.transpose(1, 2), alpha=-2.0)
    d += (b * b).sum(-1).unsqueeze(1)
    return d.clamp_min_(0.0)


def _gather(values: Tensor, index: Tensor) -> Tensor:
    """Rows of ``values`` (B, N, C) at ``index`` (B, ...) -> (B, ..., C); differentiable."""
    B, N, C = values.shape
    offset = (torch.arange(B, device=index.device) * N).view(B, *([1] * (index.ndim - 1)))
    flat = (index + offset).reshape(-1)
    return values.reshape(B * N, C).index_select(0, flat).view(*index.shape, C)


def _safe_norm(sq: Tensor, eps: float) -> Tensor:
    return sq.clamp_min(eps * eps).sqrt()


def _sq(v: tuple[Tensor, Tensor, Tensor]) -> Tensor:
    # Component-wise: a reduction over a trailing dimension of size 3 is several times slower.
    return v[0] * v[0] + v[1] * v[1] + v[2] * v[2]


def _sub(a: tuple[Tensor, ...], b: tuple[Tensor, ...]) -> tuple[Tensor, Tensor, Tensor]:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def pair_invariants(
    s: Tensor,
    r: Tensor,
    scale: float,
    eps: float,
    chiral: bool,
    out_dtype: torch.dtype | None = None,
    weights: Tensor | None = None,
    local_eps: float = 0.05,
) -> Tensor:
    """Rotation-invariant scalars of every (query ``s``, neighbour ``r``) pair.

    Args:
        s: (B, Q, 3) query points (origin = the cloud's centroid).
        r: (B, Q, k, 3) their neighbours; ``m`` is their mean over ``k`` (weighted by
            ``weights`` (B, Q, k) when given).
        scale: neighbourhood length scale; the local lengths are divided by it.
        eps: softening length of the vectors ``s, r, m`` from the origin.
        chiral: append the signed volume (a pseudo-scalar).
        out_dtype: dtype of the result (default: that of the inputs).
        weights: neighbour weights for the mean ``m`` (default: uniform).
        local_eps: softening length of the local vectors ``r-s, m-s, m-r``, times ``scale``.

    Returns:
        (B, Q, k, 12 or 13), contiguous: ``cos(s, r)`` (angle about the origin), ``|s|``, ``|r|``,
        ``|m|``, ``|r-s|/l``, ``|m-r|/l``, ``|s-m|/l``, the cosines at ``s``, ``r`` and ``m`` of
        the triangle (s, r, m), ``cos(r-s, s)``, ``cos(m-s, s)``, and optionally
        ``det[s, r-s, m-s] / (|s| |r-s| |m-s|)``. Finite, with finite gradients, for
        any input (zero vectors give cosines of 0).

    Every dot product comes from the six squared edge lengths of the tetrahedron (o, s, r, m)
    (law of cosines): exact in float64 at these scales, and ``r == s`` gives exactly 0. Norms
    are softened, ``|v| -> sqrt(|v|^2 + e^2)``, everywhere (lengths, and the denominators of
    cosines and of the signed volume): the direction of a vector much shorter than ``e`` is
    rounding noise, and softening bounds its effect on the cosines by ``noise / e`` while
    leaving vectors longer than a few ``e`` alone (a 0.1% change at ``20 e``). ``e`` is ``eps``
    for vectors from the origin and ``local_eps * scale`` for local ones: ``m`` can come
    arbitrarily close to ``s``.
    """
    if weights is None:
        m = r.mean(dim=2)  # (B, Q, 3)
    else:
        wn = weights / weights.sum(-1, keepdim=True)
        m = (r * wn.unsqueeze(-1)).sum(2)
    sv = tuple(c.unsqueeze(-1) for c in s.unbind(-1))  # (B, Q, 1) each
    mv = tuple(c.unsqueeze(-1) for c in m.unbind(-1))
    rv = r.unbind(-1)  # (B, Q, k) each
    rs, mr, ms = _sub(rv, sv), _sub(mv, rv), _sub(mv, sv)
    ss, rr, mm = _sq(sv), _sq(rv), _sq(mv)
    d_rs, d_mr, d_ms = _sq(rs), _sq(mr), _sq(ms)
    eg2, el2 = eps * eps, (local_eps * scale) ** 2
    n_s, n_r, n_m = (ss + eg2).sqrt(), (rr + eg2).sqrt(), (mm + eg2).sqrt()
    n_rs, n_mr, n_ms = (d_rs + el2).sqrt(), (d_mr + el2).sqrt(), (d_ms + el2).sqrt()
    shape = d_rs.shape
    inv = 1.0 / scale
    feats = [
        (ss + rr - d_rs) / (2.0 * n_s * n_r),  # cos of the angle s-o-r
        n_s.expand(shape),
        n_r,
        n_m.expand(shape),
        n_rs * inv,
        n_mr * inv,
        (n_ms * inv).expand(shape),
        (d_rs + d_ms - d_mr) / (2.0 * n_rs * n_ms),  # triangle (s, r, m): cos at s
        (d_rs + d_mr - d_ms) / (2.0 * n_rs * n_mr),  # cos at r
        (d_ms + d_mr - d_rs) / (2.0 * n_ms * n_mr),  # cos at m
        (rr - ss - d_rs) / (2.0 * n_rs * n_s),  # cos between r - s and s (outward offset?)
        ((mm - ss - d_ms) / (2.0 * n_ms * n_s)).expand(shape),  # cos between m - s and s
    ]
    if chiral:
        # det[s, r - s, m - s] = r . ((m - s) x s)   (the s . (...) term vanishes)
        cx = ms[1] * sv[2] - ms[2] * sv[1]
        cy = ms[2] * sv[0] - ms[0] * sv[2]
        cz = ms[0] * sv[1] - ms[1] * sv[0]
        det = rv[0] * cx + rv[1] * cy + rv[2] * cz
        feats.append(det / (n_s * n_rs * n_ms))
    out = torch.empty((*shape, len(feats)), dtype=out_dtype or s.dtype, device=s.device)
    for i, f in enumerate(feats):  # one strided copy (with the cast) per feature: cheaper than stack
        out[..., i].copy_(f)
    return out


NEIGHBOR_WEIGHT_FLOOR = 1e-6


def neighbor_weights(dist: Tensor, taper: float, eps: float) -> Tensor:
    """Weights (B, Q, k) of the k nearest neighbours from their distances ``dist`` (B, Q, k + 1),
    sorted, whose last entry ``D`` is the first point left out.

    ``w = clip((D - d) / (taper * D + eps), 0, 1) + 1e-6``: 1 well inside the neighbourhood,
    falling to ~0 at its edge. When two points swap places across the edge (a near-tie, e.g.
    after float32 rounding of a rotated cloud) both have weight ~0, so the weighted result moves
    continuously instead of jumping by one neighbour's share. The floor keeps an all-equidistant
    neighbourhood (coincident points) defined: uniform weights.
    """
    D = dist[..., -1:]
    ramp = ((D - dist[..., :-1]) / (taper * D + eps)).clamp(0.0, 1.0)
    return ramp + NEIGHBOR_WEIGHT_FLOOR


# ----------------------------------------------------------------------------------------------
# Neighbour structure
# ----------------------------------------------------------------------------------------------


def _key(query_level: int, source_level: int) -> str:
    return f"q{query_level}s{source_level}"


@dataclass(frozen=True)
class InvariantIndices(BatchedIndices):
    """Neighbour structure of a batch of clouds for one :class:`InvariantNetConfig`.

    Attributes:
        centres: per level ``l >= 1``, (B, M_l) indices of its FPS centres among the points of
            level ``l - 1`` (level 0 = the input cloud).
        neighbors: ``"q{a}s{b}"`` -> (B, N_a, k) indices of the k nearest level-``b`` points of
            every level-``a`` point, sorted by distance (k = the most any layer reads, including
            the first point outside each neighbourhood).
    """

    centres: tuple[Tensor, ...]
    neighbors: dict[str, Tensor]

    def _map(self, fn) -> InvariantIndices:
        return InvariantIndices(tuple(fn(t) for t in self.centres), {k: fn(v) for k, v in self.neighbors.items()})

    @staticmethod
    def cat(items: Sequence[InvariantIndices]) -> InvariantIndices:
        """Concatenate along the batch (e.g. per-shape cached indices into a training batch)."""
        if not items:
            raise ValueError("InvariantIndices.cat: nothing to concatenate")
        first = items[0]
        if any(len(it.centres) != len(first.centres) or set(it.neighbors) != set(first.neighbors) for it in items):
            raise ValueError("InvariantIndices.cat: items come from different configs")
        return InvariantIndices(
            tuple(torch.cat([it.centres[i] for it in items]) for i in range(len(first.centres))),
            {k: torch.cat([it.neighbors[k] for it in items]) for k in first.neighbors},
        )


def _level_sizes(num_points: int, config: InvariantNetConfig) -> list[int]:
    sizes = [num_points]
    for lv in config.levels:
        sizes.append(min(lv.centres, sizes[-1]))
    return sizes


def _required_spans(config: InvariantNetConfig) -> dict[tuple[int, int], int]:
    """(query level, source level) -> sorted neighbours needed (0 = all points, no search)."""
    need: dict[tuple[int, int], int] = {}

    def add(q: int, s: int, span: int) -> None:
        if span == 0:
            return
        need[(q, s)] = max(need.get((q, s), 0), span)

    for c in config.input_convs:
        add(0, 0, c.span)
    for li, lv in enumerate(config.levels, start=1):
        add(li, li - 1, lv.down.span)
        for c in lv.convs:
            add(li, li, c.span)
    for depth, up in enumerate(config.ups):
        coarse = len(config.levels) - depth
        fine = coarse - 1
        add(fine, coarse, INTERP_NEIGHBORS + 1)
        if up.conv is not None:
            add(fine, coarse, up.conv.span)
        for c in up.convs:
            add(fine, fine, c.span)
    return need


def _topk_smallest(d: Tensor, k: int) -> Tensor:
    k = min(k, d.shape[-1])
    return d.topk(k, dim=-1, largest=False, sorted=True).indices


def _check_points(points: Tensor) -> None:
    if not isinstance(points, Tensor) or points.ndim != 3 or points.shape[-1] != 3:
        shape = tuple(points.shape) if isinstance(points, Tensor) else type(points).__name__
        raise ValueError(f"points: expected a (B, N, 3) tensor, got {shape}")
    if not points.is_floating_point():
        raise ValueError(f"points: expected a floating-point tensor, got {points.dtype}")
    if points.shape[0] < 1 or points.shape[1] < 1:
        raise ValueError(f"points: needs at least one cloud and one point, got {tuple(points.shape)}")
    if not bool(torch.isfinite(points.detach()).all()):
        raise ValueError("points: contains NaN or infinite coordinates")


def _compute_from_normalized(X: Tensor, config: InvariantNetConfig) -> InvariantIndices:
    need = _required_spans(config)
    xyz = [X]
    rows: dict[int, Tensor] = {}  # level l -> (B, M_l, N_{l-1}) squared distances to level l-1
    centres = []
    for li, lv in enumerate(config.levels, start=1):
        idx, d = farthest_point_sampling_rows(xyz[-1], lv.centres)
        idx, d = idx.to(X.device), d.to(X.device)
        centres.append(idx)
        rows[li] = d
        xyz.append(_gather(xyz[-1], idx))
    neighbors: dict[str, Tensor] = {}
    for (q, s), span in sorted(need.items()):
        if q == s + 1:
            d = rows[q]  # reuse the FPS distance rows
        else:  # a transposed copy of the rows is slower than recomputing (float64: exact enough)
            d = _square_distances(xyz[q], xyz[s])
        neighbors[_key(q, s)] = _topk_smallest(d, span).contiguous()
    return InvariantIndices(tuple(centres), neighbors)


def compute_invariant_indices(points: Tensor, config: InvariantNetConfig) -> InvariantIndices:
    """FPS centres and sorted neighbour lists of (B, N, 3) clouds for ``config``. No autograd.

    They depend only on the clouds' shapes (pairwise distances): compute them once per shape and
    reuse them for every pose.
    """
    _check_points(points)
    with torch.no_grad():
        X = normalize_clouds(points.detach(), getattr(torch, config.geometry_dtype))
        return _compute_from_normalized(X, config)


def _check_indices(ind: InvariantIndices, B: int, sizes: list[int], config: InvariantNetConfig) -> None:
    if not isinstance(ind, InvariantIndices):
        raise ValueError(f"indices: expected InvariantIndices, got {type(ind).__name__}")
    if len(ind.centres) != len(config.levels):
        raise ValueError(f"indices: {len(ind.centres)} levels of centres, the config has {len(config.levels)}")
    for li, c in enumerate(ind.centres, start=1):
        if tuple(c.shape) != (B, sizes[li]):
            raise ValueError(f"indices: level {li} centres have shape {tuple(c.shape)}, expected {(B, sizes[li])}")
    for (q, s), span in _required_spans(config).items():
        t = ind.neighbors.get(_key(q, s))
        want = (B, sizes[q], min(span, sizes[s]))
        if t is None or tuple(t.shape) != want:
            got = None if t is None else tuple(t.shape)
            raise ValueError(f"indices: neighbours {_key(q, s)} have shape {got}, expected {want}")


# ----------------------------------------------------------------------------------------------
# Layers
# ----------------------------------------------------------------------------------------------


class _UnitMLP(nn.Module):
    """Linear + LayerNorm + ReLU per width, on channel-last tensors."""

    def __init__(self, in_channels: int, widths: Sequence[int]):
        super().__init__()
        layers: list[nn.Module] = []
        c = in_channels
        for w in widths:
            layers += [nn.Linear(c, w), nn.LayerNorm(w), nn.ReLU(inplace=True)]
            c = w
        self.net = nn.Sequential(*layers)
        self.out_channels = c

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class InvariantConv(nn.Module):
    """Low-rank continuous convolution on invariant pair scalars (see the module docstring)."""

    def __init__(self, in_channels: int, spec: InvariantConvConfig, num_geometric: int, chiral: bool = True):
        super().__init__()
        self.spec = spec
        self.chiral = bool(chiral)
        self.anchor = nn.Linear(in_channels, spec.anchors) if spec.anchors else None
        self.proj = nn.Linear(in_channels, spec.in_proj) if spec.in_proj else None
        c = spec.in_proj or in_channels
        layers: list[nn.Module] = []
        g = num_geometric + spec.anchors * (3 if self.chiral else 2)
        for w in spec.hidden:
            layers += [nn.Linear(g, w), nn.ReLU(inplace=True)]
            g = w
        layers.append(nn.Linear(g, spec.rank))
        self.kernel = nn.Sequential(*layers)
        self.out = nn.Linear(spec.rank * c, spec.out)
        self.norm = nn.LayerNorm(spec.out)
        self.glob = nn.Linear(spec.out, spec.glob) if spec.glob else None
        self.out_channels = spec.out_channels

    def anchor_invariants(self, feats: Tensor, s: Tensor, r: Tensor, src: Tensor, eps: float) -> Tensor:
        """(B, Q, k, 2 or 3 per anchor) scalars of the learned anchors (geometry dtype)."""
        assert self.anchor is not None
        w = torch.softmax(self.anchor(feats), dim=1).to(src.dtype)  # (B, Ns, A)
        a = w.transpose(1, 2) @ src  # (B, A, 3), moves with the cloud
        e2 = eps * eps  # softened norms, as in pair_invariants
        n_a = (_sq(a.unbind(-1)) + e2).sqrt()  # (B, A)
        n_s = (_sq(s.unbind(-1)) + e2).sqrt()  # (B, Q)
        n_r = (_sq(r.unbind(-1)) + e2).sqrt()  # (B, Q, k)
        k = r.shape[2]
        cos_sa = (s @ a.transpose(1, 2)) / (n_s.unsqueeze(-1) * n_a.unsqueeze(1))  # (B, Q, A)
        ra = torch.einsum("bqkd,bad->bqka", r, a)
        parts = [cos_sa.unsqueeze(2).expand(-1, -1, k, -1), ra / (n_r.unsqueeze(-1) * n_a[:, None, None])]
        if self.chiral:  # det[s, r, a] = r . (a x s)
            axs = torch.linalg.cross(a.unsqueeze(1), s.unsqueeze(2).expand(-1, -1, a.shape[1], -1), dim=-1)
            det = torch.einsum("bqkd,bqad->bqka", r, axs)
            parts.append(det / ((n_s.unsqueeze(-1) * n_r).unsqueeze(-1) * n_a[:, None, None]))
        return torch.cat(parts, dim=-1)

    def forward(
        self,
        geo: Tensor,
        feats: Tensor,
        index: Tensor | None,
        weights: Tensor | None = None,
        anchor_geometry: tuple[Tensor, Tensor, Tensor, float] | None = None,
    ) -> Tensor:
        """``geo`` (B, Q, k, G) pair scalars, ``feats`` (B, Ns, C) source features, ``index``
        (B, Q, k) neighbour indices into the sources (None: all Ns sources, k = Ns),
        ``weights`` (B, Q, k) normalised neighbour weights (None: 1/k each).
        ``anchor_geometry`` = (query xyz (B, Q, 3), neighbour xyz (B, Q, k, 3), source xyz
        (B, Ns, 3), eps), needed when the convolution has anchors."""
        if self.anchor is not None:
            if anchor_geometry is None:
                raise ValueError("this convolution has anchors: pass anchor_geometry")
            s_xyz, r_xyz, src_xyz, eps = anchor_geometry
            extra = self.anchor_invariants(feats, s_xyz, r_xyz, src_xyz, eps)
            geo = torch.cat([geo, extra.to(geo.dtype)], dim=-1)
        f = self.proj(feats) if self.proj is not None else feats
        h = self.kernel(geo)  # (B, Q, k, rank)
        k = h.shape[2]
        if weights is not None:
            h = h * weights.unsqueeze(-1)
        if index is None:
            a = torch.einsum("bqnr,bnc->bqrc", h, f)
        else:
            B, Q = index.shape[:2]
            fn = _gather(f, index)  # (B, Q, k, c)
            a = torch.matmul(h.reshape(B * Q, k, -1).transpose(1, 2), fn.reshape(B * Q, k, -1)).view(B, Q, -1)
        a = a.reshape(*a.shape[:2], -1)
        y = F.relu(self.norm(self.out(a if weights is not None else a * (1.0 / k))))
        if self.glob is not None:
            g = self.glob(y).amax(dim=1, keepdim=True).expand(-1, y.shape[1], -1)
            y = torch.cat([y, g], dim=-1)
        return y


def _interpolate(
    coarse_feats: Tensor, fine_xyz: Tensor, coarse_xyz: Tensor, index: Tensor, eps: float, taper: float
) -> Tensor:
    """Inverse-distance interpolation from the nearest coarse points.

    ``index`` (B, Nf, j) holds the sorted nearest coarse points. With ``j`` = 4 the first three
    are interpolated with weights ``taper_weight / d`` (see :func:`neighbor_weights`, the fourth
    is the boundary), so that the result is continuous when the third and fourth swap; with
    fewer (tiny clouds) all are used with weights ``1 / d``.
    """
    diff = _sub(fine_xyz.unsqueeze(2).unbind(-1), _gather(coarse_xyz, index).unbind(-1))
    d = _safe_norm(_sq(diff), eps)
    if index.shape[-1] > INTERP_NEIGHBORS:
        w = neighbor_weights(d[..., : INTERP_NEIGHBORS + 1], taper, eps) / d[..., :INTERP_NEIGHBORS]
        index = index[..., :INTERP_NEIGHBORS]
    else:
        w = 1.0 / d
    w = (w / w.sum(-1, keepdim=True)).to(coarse_feats.dtype)
    return (_gather(coarse_feats, index) * w.unsqueeze(-1)).sum(2)


# ----------------------------------------------------------------------------------------------
# Network
# ----------------------------------------------------------------------------------------------


class InvariantNet(nn.Module):
    """SE(3)-invariant per-point K-channel classifier (the student); see the module docstring.

    ``forward(points, indices=None) -> logits (B, N, K)``;
    ``encode(points, indices=None) -> (point_features (B, N, C), global_feature (B, G))``.
    """

    INPUT_CHANNELS = 2  # [1, |p|]

    def __init__(self, config: InvariantNetConfig | None = None):
        super().__init__()
        self.config = config or InvariantNetConfig()
        cfg = self.config
        G = cfg.num_geometric_features
        c = self.INPUT_CHANNELS
        self.input_convs = nn.ModuleList()
        for spec in cfg.input_convs:
            self.input_convs.append(InvariantConv(c, spec, G, cfg.chiral))
            c = spec.out_channels
        skip = [c]
        self.downs = nn.ModuleList()
        self.level_convs = nn.ModuleList()
        for lv in cfg.levels:
            self.downs.append(InvariantConv(c, lv.down, G, cfg.chiral))
            c = lv.down.out_channels
            convs = nn.ModuleList()
            for spec in lv.convs:
                convs.append(InvariantConv(c, spec, G, cfg.chiral))
                c = spec.out_channels
            self.level_convs.append(convs)
            skip.append(c)
        self.up_convs = nn.ModuleList()
        self.up_mlps = nn.ModuleList()
        self.up_level_convs = nn.ModuleList()
        for depth, up in enumerate(cfg.ups):
            fine = len(cfg.levels) - depth - 1
            conv = InvariantConv(c, up.conv, G, cfg.chiral) if up.conv is not None else nn.Identity()
            width = c + skip[fine] + (up.conv.out_channels if up.conv is not None else 0)
            self.up_convs.append(conv)
            mlp = _UnitMLP(width, up.mlp)
            self.up_mlps.append(mlp)
            c = mlp.out_channels
            convs = nn.ModuleList()
            for spec in up.convs:
                convs.append(InvariantConv(c, spec, G, cfg.chiral))
                c = spec.out_channels
            self.up_level_convs.append(convs)
        self.head_mlp = _UnitMLP(c, cfg.head)
        self.head_out = nn.Linear(self.head_mlp.out_channels, cfg.num_keypoints)

    # -- properties -----------------------------------------------------------------------------

    @property
    def point_channels(self) -> int:
        return self.config.point_channels

    @property
    def global_channels(self) -> int:
        return self.config.global_channels

    @property
    def num_keypoints(self) -> int:
        return self.config.num_keypoints

    def compute_indices(self, points: Tensor) -> InvariantIndices:
        """Neighbour structure of ``points`` (B, N, 3) for this network (see
        :func:`compute_invariant_indices`)."""
        return compute_invariant_indices(points, self.config)

    # -- forward --------------------------------------------------------------------------------

    def encode(self, points: Tensor, indices: InvariantIndices | None = None) -> tuple[Tensor, Tensor]:
        """Per-point features (B, N, C) and the global feature (B, G) (max and mean over the
        coarsest level)."""
        point_feats, global_feat = self._run(points, indices)
        return point_feats, global_feat

    def forward(self, points: Tensor, indices: InvariantIndices | None = None) -> Tensor:
        """Per-point logits (B, N, K)."""
        point_feats, _ = self._run(points, indices)
        return self.head_out(self.head_mlp(point_feats))

    def _run(self, points: Tensor, indices: InvariantIndices | None) -> tuple[Tensor, Tensor]:
        cfg = self.config
        _check_points(points)
        B, N, _ = points.shape
        gdtype = getattr(torch, cfg.geometry_dtype)
        wdtype = self.head_out.weight.dtype
        sizes = _level_sizes(N, cfg)
        X = normalize_clouds(points, gdtype)
        if indices is None:
            with torch.no_grad():
                indices = _compute_from_normalized(X.detach(), cfg)
        else:
            _check_indices(indices, B, sizes, cfg)
            indices = indices.to(points.device)
        xyz = [X]
        for c in indices.centres:
            xyz.append(_gather(xyz[-1], c))

        geo_cache: dict[tuple[int, int, int], tuple[Tensor, Tensor | None, Tensor, Tensor | None]] = {}

        def geometry(q: int, s: int, spec: InvariantConvConfig) -> tuple[Tensor, Tensor | None, Tensor, Tensor | None]:
            """Pair scalars, neighbour indices, neighbour xyz and normalised weights."""
            key = (q, s, spec.neighbors)
            if key not in geo_cache:
                ns = sizes[s]
                w = None
                if spec.neighbors == 0:  # every source point
                    idx = None
                    r = xyz[s].unsqueeze(1).expand(-1, sizes[q], -1, -1)
                    scale = 1.0
                elif spec.neighbors >= ns:  # every source point, via the sorted list
                    idx = indices.neighbors[_key(q, s)][..., :ns]
                    r = _gather(xyz[s], idx)
                    scale = 1.0
                else:
                    k = spec.neighbors
                    idx_all = indices.neighbors[_key(q, s)][..., : k + 1]
                    r_all = _gather(xyz[s], idx_all)
                    scale = math.sqrt(k / ns)
                    offsets = _sub(r_all.unbind(-1), xyz[q].unsqueeze(2).unbind(-1))
                    dist = _safe_norm(_sq(offsets), cfg.eps * scale)
                    w = neighbor_weights(dist, cfg.taper, cfg.eps * scale)
                    idx, r = idx_all[..., :k], r_all[..., :k, :]
                geo = pair_invariants(xyz[q], r, scale, cfg.eps, cfg.chiral, wdtype, w, cfg.local_eps)
                wn = None if w is None else (w / w.sum(-1, keepdim=True)).to(wdtype)
                geo_cache[key] = (geo, idx, r, wn)
            return geo_cache[key]

        def conv(module: InvariantConv, q: int, s: int, feats: Tensor) -> Tensor:
            geo, idx, r, wn = geometry(q, s, module.spec)
            anchor_geometry = (xyz[q], r, xyz[s], cfg.eps) if module.anchor is not None else None
            return module(geo, feats, idx, wn, anchor_geometry)

        norm0 = _safe_norm(_sq(X.unbind(-1)), cfg.eps).to(wdtype)
        f = torch.stack([torch.ones_like(norm0), norm0], dim=-1)
        for m in self.input_convs:
            f = conv(m, 0, 0, f)
        skips = [f]
        for li, (down, convs) in enumerate(zip(self.downs, self.level_convs), start=1):
            f = conv(down, li, li - 1, f)
            for m in convs:
                f = conv(m, li, li, f)
            skips.append(f)
        global_feat = torch.cat([f.amax(dim=1), f.mean(dim=1)], dim=-1)

        L = len(cfg.levels)
        for depth, (upc, mlp, convs) in enumerate(zip(self.up_convs, self.up_mlps, self.up_level_convs)):
            coarse, fine = L - depth, L - depth - 1
            near = indices.neighbors[_key(fine, coarse)][..., : INTERP_NEIGHBORS + 1]
            parts = [_interpolate(f, xyz[fine], xyz[coarse], near, cfg.eps, cfg.taper), skips[fine]]
            if isinstance(upc, InvariantConv):
                parts.append(conv(upc, fine, coarse, f))
            f = mlp(torch.cat(parts, dim=-1))
            for m in convs:
                f = conv(m, fine, fine, f)
        return f, global_feat
