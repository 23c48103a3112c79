"""The public entry point: load a trained student and detect SE(3)-equivariant keypoints.

```python
from useek import Detector
detector = Detector.load("airplane")          # a shipped model, or a run folder
kp = detector.detect(points)                  # points: (N, 3) in any pose
kp.xyz, kp.indices, kp.scores                 # (K, 3) input points, (K,) indices, (K,) scores
```

Detection: the cloud is brought to the model's point count (a larger cloud by deterministic,
pose-independent FPS; a cloud of that size or smaller is used as it is), the invariant network
scores every point for every channel, and :func:`~useek.geometry.nms.greedy_channel_nms` picks
one point per channel (radius in the unit-sphere frame). Keypoints are input points, so
``detect(R P + t).xyz == R detect(P).xyz + t`` exactly (same indices).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from useek.geometry.nms import greedy_channel_nms
from useek.geometry.cleaning import Cleaning
from useek.geometry.sampling import resample_cloud
from useek.geometry.validation import as_cloud
from useek.runs import load_run_model, read_run_config
from useek.training.checkpoints import CheckpointError

ZOO_DIR = Path(__file__).resolve().parent / "models_zoo"
#: Default suppression radius, in the unit-sphere frame (centroid at 0, farthest point at 1).
DEFAULT_NMS_RADIUS = 0.15
#: The fewest points a cloud may have.
MIN_POINTS = 16


@dataclass(frozen=True)
class Keypoints:
    """Detected keypoints of one cloud, in the cloud's own frame.

    Attributes:
        xyz: (K, 3) keypoint positions (points of the input cloud).
        indices: (K,) their indices into the input cloud.
        scores: (K,) the channel score of each chosen point (probability in [0, 1]).
    """

    xyz: np.ndarray
    indices: np.ndarray
    scores: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {
            "keypoints": self.xyz.tolist(),
            "indices": [int(i) for i in self.indices],
            "scores": [float(s) for s in self.scores],
        }


def shipped_models() -> list[str]:
    """Names of the models shipped with the package."""
    if not ZOO_DIR.is_dir():
        return []
    return sorted(p.name for p in ZOO_DIR.iterdir() if (p / "config.json").is_file())


def resolve_model(name_or_path: str | Path) -> Path:
    """The run folder of a shipped model name or of a path.

    Raises:
        ValueError: neither an existing folder nor a shipped model (lists the shipped ones).
    """
    if not str(name_or_path).strip():
        raise ValueError("unknown model '': give a shipped model name or a run folder")
    path = Path(name_or_path)
    if path.is_dir():
        return path
    if (ZOO_DIR / str(name_or_path) / "config.json").is_file():
        return ZOO_DIR / str(name_or_path)
    names = ", ".join(shipped_models()) or "none"
    raise ValueError(f"unknown model {str(name_or_path)!r}: not a folder and not a shipped model (shipped: {names})")


class Detector:
    """A trained student with its detection rule; see the module docstring.

    Example: keypoints are input points, so they move exactly with the cloud.
        >>> import numpy as np
        >>> from useek.geometry import apply_transform, random_transform
        >>> detector = Detector.load("airplane")
        >>> cloud = np.random.default_rng(0).normal(size=(1024, 3)) * [1.0, 0.2, 0.6]
        >>> keypoints = detector.detect(cloud)
        >>> keypoints.xyz.shape
        (5, 3)
        >>> T = random_transform(seed=1)
        >>> np.allclose(detector.detect(apply_transform(T, cloud)).xyz, apply_transform(T, keypoints.xyz))
        True
    """

    def __init__(
        self, model: torch.nn.Module, config: dict[str, Any], source: Path, nms_radius: float = DEFAULT_NMS_RADIUS, cleaning: Cleaning | None = None
    ) -> None:
        if not np.isfinite(nms_radius) or nms_radius < 0:
            raise ValueError(f"nms_radius must be finite and >= 0, got {nms_radius}")
        self.model = model.eval()
        self.config = config
        self.source = Path(source)
        self.nms_radius = float(nms_radius)
        self.cleaning = cleaning

    @classmethod
    def load(
        cls, name_or_path: str | Path, category: str | None = None, nms_radius: float = DEFAULT_NMS_RADIUS, cleaning: Cleaning | None = None
    ) -> "Detector":
        """Load a shipped model by name (see :func:`shipped_models`) or a student run folder.

        Args:
            category: when given, refuse a model trained on another category.
            cleaning: optional clean-up of every input cloud before detection (see
                :class:`useek.geometry.cleaning.Cleaning`; off by default: only its outlier
                removal keeps detection exactly equivariant).
        Raises:
            ValueError: unknown name; :class:`~useek.training.checkpoints.CheckpointError` (a
                ``ValueError``) for a missing, corrupted or mismatched model.
        """
        from useek.training.student import student_model_from_config

        run = resolve_model(name_or_path)
        config = read_run_config(run, "student", category)
        try:
            model = student_model_from_config(config)
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"{run}: the model config is malformed: {exc}") from exc
        return cls(load_run_model(run, model), config, run, nms_radius, cleaning)

    @property
    def category(self) -> str:
        return str(self.config["category"])

    @property
    def num_keypoints(self) -> int:
        return int(self.config["num_keypoints"])

    @property
    def n_points(self) -> int:
        return int(self.config["n_points"])

    def _prepare(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The checked cloud and the indices of the points the network sees (after the optional
        clean-up and the FPS reduction to the trained size)."""
        P = as_cloud(points, min_points=MIN_POINTS)
        base = self.cleaning.indices(P) if self.cleaning is not None else np.arange(P.shape[0])
        if base.size < MIN_POINTS:
            raise ValueError(f"points: only {base.size} points survive the clean-up, need at least {MIN_POINTS}")
        Q = P[base]
        if np.ptp(Q, axis=0).max() <= 1e-9 * max(1.0, float(np.abs(Q).max())):
            raise ValueError("points: all points coincide; there is no shape to find keypoints on")
        idx = base[resample_cloud(Q, self.n_points)] if Q.shape[0] > self.n_points else base
        return P, idx

    def _scores(self, logits: torch.Tensor) -> np.ndarray:
        """Per-point channel scores in [0, 1] from logits (N, K)."""
        if self.config.get("loss") == "kl":
            w = torch.softmax(logits.double(), dim=0)
            return (w / w.max(dim=0, keepdim=True).values).numpy()
        return torch.sigmoid(logits.double()).numpy()

    def _infer(self, clouds: np.ndarray) -> list[np.ndarray]:
        """Per-point channel scores of a stack of equally sized clouds (B, n, 3)."""
        with torch.no_grad():
            logits = self.model(torch.from_numpy(np.ascontiguousarray(clouds, dtype=np.float32)))
        return [self._scores(lg) for lg in logits]

    def point_scores(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(indices (n,), scores (n, K))``: which input points the network saw and their
        per-channel scores."""
        P, idx = self._prepare(points)
        return idx, self._infer(P[idx][None])[0]

    def _select(self, P: np.ndarray, idx: np.ndarray, scores: np.ndarray) -> Keypoints:
        from useek.geometry.normalization import normalize_unit_sphere

        normed, _ = normalize_unit_sphere(P[idx])
        chosen = greedy_channel_nms(normed, scores, self.nms_radius)
        return Keypoints(xyz=P[idx[chosen]].copy(), indices=idx[chosen], scores=scores[chosen, np.arange(len(chosen))])

    def detect(self, points: np.ndarray) -> Keypoints:
        """Keypoints of one (N, 3) cloud in any pose (see the module docstring)."""
        P, idx = self._prepare(points)
        return self._select(P, idx, self._infer(P[idx][None])[0])

    def detect_batch(self, clouds: Sequence[np.ndarray] | np.ndarray) -> list[Keypoints]:
        """Keypoints of several clouds; clouds with the same point count run as one batch."""
        prepared = [self._prepare(c) for c in clouds]
        out: list[Keypoints | None] = [None] * len(prepared)
        groups: dict[int, list[int]] = {}
        for i, (_, idx) in enumerate(prepared):
            groups.setdefault(len(idx), []).append(i)
        for members in groups.values():
            scores = self._infer(np.stack([prepared[i][0][prepared[i][1]] for i in members]))
            for j, i in enumerate(members):
                P, idx = prepared[i]
                out[i] = self._select(P, idx, scores[j])
        return [k for k in out if k is not None]
