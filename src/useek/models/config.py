"""Architecture configs of the teacher (PointNet++ MSG encoder + Skeleton Merger head).

Every config is a frozen dataclass that validates itself on construction and round-trips through
plain JSON types: ``Config.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg``. Checkpoints
store ``to_dict()`` next to the weights, so a change of architecture is caught when loading.

Two sizes are provided:

* the CPU default (``PointNet2Config()`` / ``SkeletonMergerConfig()``), a real PointNet++ MSG
  segmentation network (3 set-abstraction levels with two ball-query scales each, 3 feature
  propagation levels) sized for 1024-point clouds so that a teacher trains in minutes on 2 cores;
* ``.original()``, the sizes of the reference Skeleton Merger code (4 levels 1024/256/64/16
  centres on 2048 points, radii 0.05/0.1 ... 0.4/0.8, 16/32 samples, PointNet++ MSG widths).

Lengths (radii) are in the unit-sphere frame of the project: centroid at 0, largest point norm 1.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from useek.checks import JsonConfig, as_float, as_int, as_ints, check_config_keys, check_fields
from useek.models.invariant.config import InvariantNetConfig

__all__ = [
    "PointNet2Config",
    "SetAbstractionConfig",
    "SkeletonLossConfig",
    "SkeletonMergerConfig",
]


@dataclass(frozen=True)
class SetAbstractionConfig(JsonConfig):
    """One multi-scale-grouping set-abstraction level.

    Attributes:
        centres: number of FPS centres of this level.
        radii: one ball radius per scale (unit-sphere units), increasing.
        samples: neighbours per centre for each scale (the nearest ones inside the ball, padded
            with the nearest point when the ball holds fewer).
        mlps: output widths of the shared MLP of each scale; the level's feature width is the
            sum of the last widths.
    """

    centres: int
    radii: tuple[float, ...]
    samples: tuple[int, ...]
    mlps: tuple[tuple[int, ...], ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "centres", as_int(self.centres, "centres", 1))
        if isinstance(self.radii, (str, bytes, Mapping)) or not isinstance(self.radii, (tuple, list)) or not self.radii:
            raise ValueError(f"radii: expected a non-empty sequence of radii, got {self.radii!r}")
        object.__setattr__(self, "radii", tuple(as_float(r, "radii entry", 0.0, low_open=True) for r in self.radii))
        object.__setattr__(self, "samples", as_ints(self.samples, "samples"))
        if isinstance(self.mlps, (str, bytes, Mapping)) or not isinstance(self.mlps, (tuple, list)):
            raise ValueError(f"mlps: expected a sequence of width sequences, got {self.mlps!r}")
        object.__setattr__(self, "mlps", tuple(as_ints(m, "mlps") for m in self.mlps))
        if not (len(self.radii) == len(self.samples) == len(self.mlps)):
            raise ValueError(
                "radii, samples and mlps need one entry per scale, got "
                f"{len(self.radii)}, {len(self.samples)}, {len(self.mlps)}"
            )
        if any(len(m) == 0 for m in self.mlps):
            raise ValueError("every scale needs at least one MLP layer")

    @property
    def out_channels(self) -> int:
        """Feature width of the level (concatenation of the scales)."""
        return sum(m[-1] for m in self.mlps)


def _default_levels() -> tuple[SetAbstractionConfig, ...]:
    return (
        SetAbstractionConfig(256, (0.1, 0.2), (16, 32), ((16, 16, 32), (32, 32, 64))),
        SetAbstractionConfig(64, (0.2, 0.4), (16, 32), ((32, 32, 64), (32, 48, 64))),
        SetAbstractionConfig(16, (0.4, 0.8), (16, 32), ((128, 128, 256), (128, 128, 256))),
    )


@dataclass(frozen=True)
class PointNet2Config(JsonConfig):
    """PointNet++ MSG segmentation encoder.

    Attributes:
        levels: the set-abstraction levels, from the input points down; centre counts must
            decrease.
        fp_mlps: one unit-MLP per feature-propagation step, deepest first (``fp_mlps[0]`` maps the
            last level onto the one before, ``fp_mlps[-1]`` maps onto the input points). One
            entry per level.
        num_points: the cloud size the sizes were designed for (informational; any N >= the
            first level's centres works).
        normalize_offsets: divide the grouped relative coordinates by the ball radius (keeps the
            first MLP input at unit scale for every level); the reference code does not.
        xyz_skip: feed the input coordinates as skip features to the last propagation step (the
            reference code has no input features there).
    """

    levels: tuple[SetAbstractionConfig, ...] = field(default_factory=_default_levels)
    fp_mlps: tuple[tuple[int, ...], ...] = ((256, 256), (128, 128), (128, 64))
    num_points: int = 1024
    normalize_offsets: bool = True
    xyz_skip: bool = True

    def __post_init__(self) -> None:
        levels = tuple(
            lv if isinstance(lv, SetAbstractionConfig) else SetAbstractionConfig.from_dict(lv)
            for lv in self.levels
        )
        object.__setattr__(self, "levels", levels)
        if isinstance(self.fp_mlps, (str, bytes, Mapping)) or not isinstance(self.fp_mlps, (tuple, list)):
            raise ValueError(f"fp_mlps: expected a sequence of width sequences, got {self.fp_mlps!r}")
        object.__setattr__(self, "fp_mlps", tuple(as_ints(m, "fp_mlps") for m in self.fp_mlps))
        check_fields(self)  # num_points, normalize_offsets, xyz_skip
        if not levels:
            raise ValueError("PointNet2Config needs at least one set-abstraction level")
        counts = [lv.centres for lv in levels]
        if any(b >= a for a, b in zip(counts, counts[1:])):
            raise ValueError(f"centre counts must strictly decrease, got {counts}")
        if self.num_points < counts[0]:
            raise ValueError(f"num_points {self.num_points} < first level's {counts[0]} centres")
        if len(self.fp_mlps) != len(levels):
            raise ValueError(f"need one fp_mlps entry per level ({len(levels)}), got {len(self.fp_mlps)}")
        if any(len(m) == 0 for m in self.fp_mlps):
            raise ValueError("every feature-propagation step needs at least one layer")

    @property
    def point_channels(self) -> int:
        """Width of the per-point output features."""
        return self.fp_mlps[-1][-1]

    @property
    def global_channels(self) -> int:
        """Width of the global feature (max over the last level)."""
        return self.levels[-1].out_channels

    @classmethod
    def original(cls) -> PointNet2Config:
        """The reference sizes: PointNet++ MSG segmentation as used by Skeleton Merger."""
        return cls(
            levels=(
                SetAbstractionConfig(1024, (0.05, 0.1), (16, 32), ((16, 16, 32), (32, 32, 64))),
                SetAbstractionConfig(256, (0.1, 0.2), (16, 32), ((64, 64, 128), (64, 96, 128))),
                SetAbstractionConfig(64, (0.2, 0.4), (16, 32), ((128, 196, 256), (128, 196, 256))),
                SetAbstractionConfig(16, (0.4, 0.8), (16, 32), ((256, 256, 512), (256, 384, 512))),
            ),
            fp_mlps=((512, 512), (512, 512), (256, 256), (128, 128)),
            num_points=2048,
            normalize_offsets=False,
            xyz_skip=False,
        )


@dataclass(frozen=True)
class SkeletonMergerConfig:
    """Skeleton Merger teacher: encoder + keypoint head + skeleton decoder + activation MLP.

    Attributes:
        num_keypoints: K (>= 2); there are K(K-1)/2 skeletons, one per keypoint pair.
        encoder: the PointNet++ encoder (the paper's teacher), or an
            :class:`~useek.models.invariant.config.InvariantNetConfig`: the "Skeleton Merger w/ SPRIN
            encoder" baseline, whose per-point scores and global feature (hence keypoint
            weights and activations) are SE(3)-invariant, so its keypoints are equivariant.
        head_hidden: widths of the per-point head between the encoder and the K channel scores.
        head_dropout: dropout before the last head layer (train mode only; 0 disables).
        activation_mlp: hidden widths of the MLP from the global feature to the per-pair
            activations (reference: 1024-512-256-pairs, i.e. ``(512, 256)`` after a 1024-wide
            global feature).
        skeleton_samples: points per skeleton. The reference code uses about one point per
            0.01 of segment length clamped to 15..200, recomputed from the batch at each step;
            here the count is fixed so the skeletons form one (B, pairs, S, 3) tensor. In the
            unit-sphere frame keypoint segments are 0.3 to 2 long, so 32 samples put them
            0.01-0.06 apart, below the spacing of a 1024-point cloud.
        offset_init_std: standard deviation of the initial learnable offsets (reference 0.002).
    """

    num_keypoints: int = 10
    encoder: Any = field(default_factory=PointNet2Config)
    head_hidden: tuple[int, ...] = (64,)
    head_dropout: float = 0.0
    activation_mlp: tuple[int, ...] = (256, 128)
    skeleton_samples: int = 32
    offset_init_std: float = 0.002

    def __post_init__(self) -> None:
        object.__setattr__(self, "encoder", _encoder_config(self.encoder))
        object.__setattr__(self, "num_keypoints", as_int(self.num_keypoints, "num_keypoints", 2))  # skeletons join pairs
        object.__setattr__(self, "head_hidden", as_ints(self.head_hidden, "head_hidden"))
        object.__setattr__(self, "activation_mlp", as_ints(self.activation_mlp, "activation_mlp"))
        object.__setattr__(self, "skeleton_samples", as_int(self.skeleton_samples, "skeleton_samples", 2))
        object.__setattr__(self, "head_dropout", as_float(self.head_dropout, "head_dropout", 0.0, 1.0, high_open=True))
        object.__setattr__(self, "offset_init_std", as_float(self.offset_init_std, "offset_init_std", 0.0))

    @property
    def num_pairs(self) -> int:
        return self.num_keypoints * (self.num_keypoints - 1) // 2

    @property
    def encoder_kind(self) -> str:
        """``"pointnet2"`` or ``"invariant"``."""
        return "pointnet2" if isinstance(self.encoder, PointNet2Config) else "invariant"

    @classmethod
    def with_invariant_encoder(cls, num_keypoints: int = 10, num_points: int = 1024) -> SkeletonMergerConfig:
        """The "w/ SPRIN encoder" baseline: our invariant network as the encoder, in its ``fast``
        configuration (levels N -> 128 -> 32), which halves the CPU training step against the
        student's default (0.63 vs 1.14 s per 16 clouds of 1024 points on one thread)."""
        return cls(num_keypoints=num_keypoints, encoder=replace(InvariantNetConfig.fast(num_keypoints), num_points=num_points))

    @classmethod
    def original(cls, num_keypoints: int = 10) -> SkeletonMergerConfig:
        """Reference sizes (2048 points; activation MLP 1024-512-256-pairs; head 128-128-K)."""
        return cls(
            num_keypoints=num_keypoints,
            encoder=PointNet2Config.original(),
            head_hidden=(128,),
            head_dropout=0.0,
            activation_mlp=(512, 256),
            skeleton_samples=64,
            offset_init_std=0.002,
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["encoder"] = self.encoder.to_dict()
        d["encoder_kind"] = self.encoder_kind
        d["head_hidden"] = list(self.head_hidden)
        d["activation_mlp"] = list(self.activation_mlp)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SkeletonMergerConfig:
        data = dict(data)
        kind = data.pop("encoder_kind", "pointnet2")  # configs written before the choice existed
        data = check_config_keys(cls, data)
        if "encoder" in data:
            data["encoder"] = _encoder_config(data["encoder"], kind)
        return cls(**data)


def _encoder_config(value: Any, kind: str = "pointnet2") -> Any:
    """An encoder config object from itself or its dict (``kind`` says which class)."""
    if isinstance(value, (PointNet2Config, InvariantNetConfig)):
        return value
    if not isinstance(value, Mapping):
        raise ValueError(f"encoder: expected a config or a mapping, got {type(value).__name__}")
    if kind == "pointnet2":
        return PointNet2Config.from_dict(value)
    if kind == "invariant":
        return InvariantNetConfig.from_dict(value)
    raise ValueError(f"encoder_kind must be 'pointnet2' or 'invariant', got {kind!r}")


@dataclass(frozen=True)
class SkeletonLossConfig(JsonConfig):
    """Weights of the composite Chamfer loss (see :mod:`useek.training.skeleton_loss`).

    Attributes:
        coverage_penalty: weight of the activation mass left uncovered (reference 20).
        offset_weight: weight of the sum of squared skeleton offsets (reference 0.01).
        eps: added to squared distances before the square root (reference 1e-4).
    """

    coverage_penalty: float = 20.0
    offset_weight: float = 0.01
    eps: float = 1e-4

    def __post_init__(self) -> None:
        for name in ("coverage_penalty", "offset_weight", "eps"):
            object.__setattr__(self, name, as_float(getattr(self, name), name, 0.0))
