"""The SE(3) KeypointNet protocol: move each test shape randomly, detect, score.

Every method evaluated with the same seed sees the same transform for the same shape (the
transform of shape ``i`` is drawn from ``default_rng([seed, i])``), so rows of a table are
comparable shape by shape.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from useek.data.records import KeypointShape
from useek.evaluation.metrics import dual_alignment_score, pooled_miou, threshold_curve
from useek.evaluation.registry import KeypointMethod
from useek.geometry.transforms import apply_transform, random_transform
from useek.io import atomic_write_json

#: ``perturb(moved_points, shape, transform, rng) -> points``: a degradation of the moved cloud.
Perturbation = Callable[[np.ndarray, KeypointShape, np.ndarray, np.random.Generator], np.ndarray]

#: The paper's threshold: 0.2 in units where the longest canonical span is 2.
THRESHOLD_FACTOR = 0.1
#: Threshold factors (times the longest canonical span) of the reported curve.
CURVE_FACTORS = tuple(round(0.01 * i, 2) for i in range(1, 21))
#: Translations are uniform in a cube of this half-width (a 1-unit cube).
TRANSLATION_RANGE = 0.5


def shape_transform(seed: int, index: int, translation_range: float = TRANSLATION_RANGE) -> np.ndarray:
    """The seeded random SE(3) transform applied to test shape ``index``."""
    return random_transform(np.random.default_rng([seed, index]), translation_range)


@dataclass
class EvaluationResult:
    """Everything one (method, category, split) evaluation produced."""

    method: str
    category: str
    split: str
    seed: int
    transformed: bool
    model_ids: list[str]
    pred: np.ndarray  # (S, K, 3) in the moved frame
    gt: np.ndarray  # (S, G, 3) in the moved frame
    thresholds: np.ndarray  # (S,) absolute
    transforms: np.ndarray  # (S, 4, 4) applied to each canonical shape
    seconds_per_cloud: float
    curve_factors: tuple[float, ...] = CURVE_FACTORS
    miou: float = field(init=False)
    das: float = field(init=False)
    curve: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.miou = pooled_miou(list(self.pred), list(self.gt), self.thresholds)
        self.das = dual_alignment_score(self.pred, self.gt) if len(self.pred) > 1 else float("nan")
        spans = self.thresholds / THRESHOLD_FACTOR
        self.curve = threshold_curve(list(self.pred), list(self.gt), spans, self.curve_factors)

    def metrics(self) -> dict:
        """The JSON summary (``metrics.json``)."""
        return {
            "method": self.method,
            "category": self.category,
            "split": self.split,
            "seed": self.seed,
            "transformed": self.transformed,
            "n_shapes": len(self.model_ids),
            "miou": self.miou,
            "das": self.das,
            "seconds_per_cloud": self.seconds_per_cloud,
            "threshold_factor": THRESHOLD_FACTOR,
            "threshold_curve": {
                "factors_of_longest_span": list(self.curve_factors),
                "miou": [float(v) for v in self.curve],
            },
        }

    def save(self, out_dir: Path) -> None:
        """Write ``metrics.json`` and ``predictions.npz`` into ``out_dir``."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out_dir / "metrics.json", self.metrics())
        np.savez_compressed(
            out_dir / "predictions.npz",
            pred=self.pred.astype(np.float32),
            gt=self.gt.astype(np.float32),
            thresholds=self.thresholds.astype(np.float32),
            model_ids=np.asarray(self.model_ids),
            transforms=self.transforms.astype(np.float32),
        )


def evaluate_method(
    method: KeypointMethod,
    shapes: list[KeypointShape],
    category: str,
    split: str = "test",
    seed: int = 0,
    transform: bool = True,
    progress: bool = False,
    perturb: Perturbation | None = None,
) -> EvaluationResult:
    """Run ``method`` on every shape (moved by its seeded SE(3) transform unless ``transform`` is
    False) and score it against the moved ground truth. ``perturb(moved_points, shape, transform,
    rng)`` degrades each moved cloud first (rng seeded per shape from ``seed``); the ground
    truth is not degraded.

    Raises:
        ValueError: no shapes, or the method returned keypoints of the wrong shape or non-finite.
    """
    if not shapes:
        raise ValueError(f"no {category} shapes to evaluate in split {split!r}")
    preds, gts, thresholds, transforms = [], [], [], []
    elapsed = 0.0
    iterator = _progress(shapes, f"{method.name} on {category}") if progress else shapes
    for i, shape in enumerate(iterator):
        T = shape_transform(seed, i) if transform else np.eye(4)
        moved = apply_transform(T, shape.points).astype(np.float32)
        if perturb is not None:
            moved = np.asarray(perturb(moved, shape, T, np.random.default_rng([seed, i, 1])), dtype=np.float32)
        start = time.perf_counter()
        pred = np.asarray(method.detect(moved), dtype=np.float64)
        elapsed += time.perf_counter() - start
        if pred.ndim != 2 or pred.shape[1] != 3 or not np.isfinite(pred).all():
            raise ValueError(
                f"method {method.name!r} returned invalid keypoints for {shape.model_id}: "
                f"shape {pred.shape}, finite={bool(np.isfinite(pred).all())}"
            )
        preds.append(pred)
        gts.append(apply_transform(T, shape.keypoints_xyz))
        thresholds.append(THRESHOLD_FACTOR * shape.canonical_span())
        transforms.append(T)
    if len({p.shape[0] for p in preds}) != 1:
        raise ValueError(f"method {method.name!r} returned a varying number of keypoints")
    return EvaluationResult(
        method=method.name,
        category=category,
        split=split,
        seed=seed,
        transformed=transform,
        model_ids=[s.model_id for s in shapes],
        pred=np.stack(preds),
        gt=np.stack(gts),
        thresholds=np.asarray(thresholds),
        transforms=np.stack(transforms),
        seconds_per_cloud=elapsed / len(shapes),
    )


def _progress(items: list, description: str):
    from rich.progress import track

    return track(items, description=description, transient=True)
