"""Which teacher channels the student keeps, chosen on the validation split.

A teacher trained from scratch numbers its keypoints arbitrarily, so a category's "keep M
channels" rule (the paper keeps 4 of 6 guitar keypoints and 3 of 4 knife keypoints, picked by
hand) is applied per run: on the canonical validation clouds, each channel's hit rate is the
fraction of shapes where its keypoint lies within the evaluation threshold of some annotated
keypoint; the M channels with the highest rates are kept (ties: lower channel first). This uses
validation annotations, never the test split, like the paper's manual choice.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from useek.evaluation.protocol import THRESHOLD_FACTOR
from useek.training.teacher_metrics import best_channels, hit_rates


def channel_hit_rates(teacher_run: Path, data_root: Path, split: str = "val") -> np.ndarray:
    """Hit rate (K,) of every teacher channel on the canonical clouds of ``split``."""
    from useek.baselines.skeleton_merger import TeacherDetector
    from useek.data.keypointnet import load_category

    detector = TeacherDetector(Path(teacher_run))
    shapes = list(load_category(Path(data_root), detector.config["category"], split=split).shapes)
    if not shapes:
        raise ValueError(f"no annotated {split} shapes under {data_root} to choose teacher channels on")
    keypoints = [detector.detect(shape.points) for shape in shapes]
    thresholds = np.asarray([THRESHOLD_FACTOR * shape.canonical_span() for shape in shapes])
    return hit_rates(keypoints, [shape.keypoints_xyz for shape in shapes], thresholds)


def select_channels(teacher_run: Path, data_root: Path, count: int, split: str = "val") -> list[int]:
    """The ``count`` channels with the highest validation hit rate, in increasing order."""
    return best_channels(channel_hit_rates(teacher_run, data_root, split), count)
