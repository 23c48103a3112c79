"""Pseudo-labels: turn teacher keypoints into K-channel per-point masks for the student.

For each cloud, each teacher keypoint is first pushed away from the centroid by ``expansion``
(teacher keypoints are convex combinations of the points, so they sit slightly inside the
shape), then every point's distance to it is min-max normalised over the cloud; points below
``threshold`` are the positives of that channel (about 1-4 % of the points at the defaults).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from useek.checks import check_fields
from useek.provenance import portable_path
from useek.training.checkpoints import CheckpointError, atomic_write_bytes, atomic_write_json, read_json

LABELS_ARRAYS = "labels.npz"
LABELS_META = "labels.json"


def expand_keypoints(points: np.ndarray, keypoints: np.ndarray, expansion: float) -> np.ndarray:
    """Scale keypoints about the cloud centroid by ``expansion``."""
    center = np.asarray(points, dtype=np.float64).mean(axis=0)
    return center + expansion * (np.asarray(keypoints, dtype=np.float64) - center)


def keypoint_masks(points: np.ndarray, keypoints: np.ndarray, expansion: float = 1.2, threshold: float = 0.10) -> np.ndarray:
    """Boolean masks (N, K): point n is a positive of channel k (see the module docstring).

    The nearest point of every channel is always positive, so no channel is empty.
    """
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold must be in (0, 1), got {threshold}")
    if expansion <= 0:
        raise ValueError(f"expansion must be positive, got {expansion}")
    P = np.asarray(points, dtype=np.float64)
    kp = expand_keypoints(P, keypoints, expansion)
    d = np.linalg.norm(P[:, None, :] - kp[None, :, :], axis=-1)
    lo, hi = d.min(axis=0), d.max(axis=0)
    normed = (d - lo) / np.maximum(hi - lo, 1e-12)
    return normed < threshold


@dataclass
class LabelSettings:
    """How a label set was made; stored with it and checked by the student trainer."""

    teacher_run: str
    teacher_fingerprint: str
    data_root: str
    category: str
    data_fingerprint: str
    channels: list[int]
    expansion: float
    threshold: float
    n_points: int

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass
class LabelSet:
    """Per-shape clouds, masks and teacher outputs of one category (train and val splits)."""

    settings: LabelSettings
    split: np.ndarray  # (S,) "train" / "val"
    model_ids: np.ndarray  # (S,)
    points: np.ndarray  # (S, N, 3) float32, KeypointNet frame, the student's input points
    masks: np.ndarray  # (S, N, K) bool
    teacher_keypoints: np.ndarray  # (S, K, 3) float32, KeypointNet frame, before expansion
    teacher_weights: np.ndarray  # (S, K, N) float32, the teacher's distribution over points

    def positive_rate(self) -> list[float]:
        """Fraction of positive points per channel, over all shapes."""
        return [float(v) for v in self.masks.mean(axis=(0, 1))]

    def subset(self, split: str) -> dict[str, np.ndarray]:
        """Arrays of one split."""
        keep = self.split == split
        return {
            "points": self.points[keep],
            "masks": self.masks[keep],
            "teacher_weights": self.teacher_weights[keep],
            "model_ids": self.model_ids[keep],
        }

    def save(self, out: Path) -> None:
        """Write ``labels.npz`` and ``labels.json`` (settings + positive rates) atomically."""
        import io

        out = Path(out)
        buffer = io.BytesIO()
        np.savez_compressed(
            buffer,
            split=self.split,
            model_ids=self.model_ids,
            points=self.points.astype(np.float32),
            masks=self.masks,
            teacher_keypoints=self.teacher_keypoints.astype(np.float32),
            teacher_weights=self.teacher_weights.astype(np.float32),
        )
        atomic_write_bytes(out / LABELS_ARRAYS, buffer.getvalue())
        atomic_write_json(
            out / LABELS_META,
            {
                "settings": asdict(self.settings),
                "shapes": {s: int((self.split == s).sum()) for s in ("train", "val")},
                "positive_rate_per_channel": self.positive_rate(),
            },
        )

    @classmethod
    def load(cls, path: Path) -> "LabelSet":
        """Read a label set written by :meth:`save`, refusing incomplete or foreign folders."""
        path = Path(path)
        meta = read_json(path / LABELS_META, "label set description")
        try:
            settings = LabelSettings(**meta["settings"])
        except (KeyError, TypeError) as exc:
            raise CheckpointError(f"{path / LABELS_META} is not a useek label description: {exc}") from exc
        if not (path / LABELS_ARRAYS).is_file():
            raise CheckpointError(f"label arrays not found: {path / LABELS_ARRAYS}")
        try:
            with np.load(path / LABELS_ARRAYS, allow_pickle=False) as z:
                arrays = {k: z[k] for k in ("split", "model_ids", "points", "masks", "teacher_keypoints", "teacher_weights")}
        except (OSError, ValueError, KeyError) as exc:
            raise CheckpointError(f"label arrays {path / LABELS_ARRAYS} are corrupted: {exc}") from exc
        S, N, K = arrays["masks"].shape
        if arrays["points"].shape != (S, N, 3) or len(settings.channels) != K:
            raise CheckpointError(f"label set {path} is inconsistent: masks {arrays['masks'].shape}, points {arrays['points'].shape}")
        return cls(settings=settings, **arrays)


def describe(labels: LabelSet) -> str:
    """One-line human summary."""
    rates = ", ".join(f"{100 * r:.1f}%" for r in labels.positive_rate())
    return (
        f"{labels.settings.category}: {len(labels.model_ids)} shapes, K={len(labels.settings.channels)}, "
        f"positives per channel {rates}"
    )


__all__ = ["LabelSet", "LabelSettings", "describe", "expand_keypoints", "keypoint_masks"]


def file_fingerprint(path: Path) -> str:
    """SHA-256 prefix of a file's bytes (identifies the teacher weights a label set came from)."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def labels_data_fingerprint(data_root: Path, category: str, n_points: int = 2048) -> str:
    """The fingerprint :func:`make_labels` records for ``data_root``'s train and validation
    clouds of ``category`` (model ids and the clouds resampled to ``n_points``): the identity of
    the data labels are made from, whatever folder holds it."""
    from useek.data.keypointnet import load_category
    from useek.geometry.sampling import resample_cloud
    from useek.training.checkpoints import array_fingerprint

    ids, points = [], []
    for split in ("train", "val"):
        for shape in load_category(Path(data_root), category, split=split, semantic_ids=None).shapes:
            ids.append(shape.model_id)
            points.append(shape.points[resample_cloud(shape.points, n_points)].astype(np.float32))
    if not ids:
        raise ValueError(f"no train/val shapes of {category!r} under {data_root}")
    return array_fingerprint("|".join(ids), np.stack(points))


def make_labels(
    teacher_run: Path,
    data_root: Path,
    channels: list[int] | None = None,
    expansion: float = 1.2,
    threshold: float = 0.10,
    n_points: int = 2048,
    progress: bool = True,
) -> LabelSet:
    """Run the teacher on every canonical train/val cloud and turn its keypoints into masks.

    Args:
        teacher_run: a teacher run folder.
        data_root: the KeypointNet-format root the teacher was trained on.
        channels: teacher channels to keep, in order (default: all).
        expansion: see :func:`keypoint_masks`.
        threshold: see :func:`keypoint_masks`.
        n_points: size of the student's input clouds (deterministic FPS from the stored clouds;
            the teacher runs on its own FPS subset of those points, so its weights are spread
            onto them with zeros elsewhere).
    """
    from useek.baselines.skeleton_merger import TeacherDetector
    from useek.data.keypointnet import load_category
    from useek.geometry.sampling import resample_cloud
    from useek.training.checkpoints import MODEL_FILE, array_fingerprint

    detector = TeacherDetector(Path(teacher_run))
    category = detector.config["category"]
    K = int(detector.config["num_keypoints"])
    if channels is None:
        channels = list(range(K))
    bad = [c for c in channels if not 0 <= c < K]
    if bad or len(set(channels)) != len(channels) or not channels:
        raise ValueError(f"channels {channels} must be distinct teacher channels in 0..{K - 1}")
    detector.channels = list(channels)
    rows: dict[str, list] = {k: [] for k in ("split", "model_ids", "points", "masks", "teacher_keypoints", "teacher_weights")}
    for split in ("train", "val"):
        shapes = list(load_category(Path(data_root), category, split=split, semantic_ids=None).shapes)
        iterator = shapes
        if progress:
            from rich.progress import track

            iterator = track(shapes, description=f"labelling {category}/{split}", transient=True)
        for shape in iterator:
            pts = shape.points[resample_cloud(shape.points, n_points)]
            keypoints, teacher_w, teacher_idx = detector.predict(pts)
            weights = np.zeros((len(channels), n_points))
            np.add.at(weights, (slice(None), teacher_idx), teacher_w)
            rows["split"].append(split)
            rows["model_ids"].append(shape.model_id)
            rows["points"].append(pts.astype(np.float32))
            rows["masks"].append(keypoint_masks(pts, keypoints, expansion, threshold))
            rows["teacher_keypoints"].append(keypoints.astype(np.float32))
            rows["teacher_weights"].append(weights.astype(np.float32))
    if not rows["split"]:
        raise ValueError(f"no train/val shapes of {category!r} under {data_root}")
    arrays = {k: np.stack(v) if k not in ("split", "model_ids") else np.asarray(v) for k, v in rows.items()}
    settings = LabelSettings(
        teacher_run=portable_path(teacher_run),
        teacher_fingerprint=file_fingerprint(Path(teacher_run) / MODEL_FILE),
        data_root=portable_path(data_root),
        category=category,
        data_fingerprint=array_fingerprint("|".join(arrays["model_ids"]), arrays["points"]),
        channels=[int(c) for c in channels],
        expansion=float(expansion),
        threshold=float(threshold),
        n_points=int(arrays["points"].shape[1]),
    )
    return LabelSet(settings=settings, **arrays)
