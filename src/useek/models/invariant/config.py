"""Architecture configs of the student network (:class:`InvariantNetConfig` and its parts).

Frozen dataclasses that validate themselves on construction (:mod:`useek.checks`) and round-trip
through plain JSON types: ``Config.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from useek.checks import JsonConfig, as_bool, as_float, as_int, as_ints

__all__ = [
    "INTERP_NEIGHBORS",
    "InvariantConvConfig",
    "InvariantLevelConfig",
    "InvariantNetConfig",
    "InvariantUpConfig",
]

#: Coarse points each fine point interpolates from (the decoder's inverse-distance weights).
INTERP_NEIGHBORS = 3


@dataclass(frozen=True)
class InvariantConvConfig(JsonConfig):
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
        object.__setattr__(self, "out", as_int(self.out, "out", 1))
        object.__setattr__(self, "neighbors", as_int(self.neighbors, "neighbors", 0))
        object.__setattr__(self, "rank", as_int(self.rank, "rank", 1))
        object.__setattr__(self, "hidden", as_ints(self.hidden, "hidden"))
        object.__setattr__(self, "in_proj", as_int(self.in_proj, "in_proj", 0))
        object.__setattr__(self, "glob", as_int(self.glob, "glob", 0))
        object.__setattr__(self, "anchors", as_int(self.anchors, "anchors", 0))

    @property
    def out_channels(self) -> int:
        return self.out + self.glob

    @property
    def span(self) -> int:
        """Sorted nearest points this convolution reads: its neighbours and the first point
        outside them (the taper's boundary); 0 means all."""
        return self.neighbors + 1 if self.neighbors else 0


def _conv(value: Any) -> InvariantConvConfig:
    return value if isinstance(value, InvariantConvConfig) else InvariantConvConfig.from_dict(value)


def _convs(values: Any, name: str) -> tuple[InvariantConvConfig, ...]:
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, Sequence):
        raise ValueError(f"{name}: expected a sequence of convolution configs, got {values!r}")
    return tuple(_conv(v) for v in values)


@dataclass(frozen=True)
class InvariantLevelConfig(JsonConfig):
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
        object.__setattr__(self, "centres", as_int(self.centres, "centres", 1))
        object.__setattr__(self, "down", _conv(self.down))
        object.__setattr__(self, "convs", _convs(self.convs, "convs"))
        if self.down.neighbors == 0:
            raise ValueError("a level's down convolution needs neighbors > 0")

    @property
    def out_channels(self) -> int:
        return (self.convs[-1] if self.convs else self.down).out_channels


@dataclass(frozen=True)
class InvariantUpConfig(JsonConfig):
    """One decoder step, from a level to the next finer one.

    The fine points get ``[3-NN interpolation of the coarse features, the fine skip features,
    up-convolution output (if ``conv``)]``, mixed by the unit MLP ``mlp`` (at least one width),
    then the in-level convolutions ``convs`` among the fine points.
    """

    mlp: tuple[int, ...]
    conv: InvariantConvConfig | None = None
    convs: tuple[InvariantConvConfig, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "mlp", as_ints(self.mlp, "mlp", allow_empty=False))
        object.__setattr__(self, "conv", None if self.conv is None else _conv(self.conv))
        object.__setattr__(self, "convs", _convs(self.convs, "convs"))
        if self.conv is not None and self.conv.neighbors == 0:
            raise ValueError("an up convolution needs neighbors > 0")

    @property
    def out_channels(self) -> int:
        return self.convs[-1].out_channels if self.convs else self.mlp[-1]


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
class InvariantNetConfig(JsonConfig):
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
        object.__setattr__(self, "num_keypoints", as_int(self.num_keypoints, "num_keypoints", 1))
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
        object.__setattr__(self, "head", as_ints(self.head, "head"))
        object.__setattr__(self, "chiral", as_bool(self.chiral, "chiral"))
        object.__setattr__(self, "eps", as_float(self.eps, "eps", 0.0, 0.1, low_open=True, high_open=True))
        object.__setattr__(self, "local_eps", as_float(self.local_eps, "local_eps", 0.0, 1.0, low_open=True, high_open=True))
        object.__setattr__(self, "taper", as_float(self.taper, "taper", 0.0, 1.0, low_open=True))
        if self.geometry_dtype not in ("float64", "float32"):
            raise ValueError(f"geometry_dtype must be 'float64' or 'float32', got {self.geometry_dtype!r}")
        object.__setattr__(self, "num_points", as_int(self.num_points, "num_points", 1))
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
