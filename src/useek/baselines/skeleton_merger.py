"""The teacher as a keypoint method: Skeleton Merger applied to a cloud in any pose.

Registered as ``teacher``; evaluated on canonical clouds it is the paper's upper reference, under
SE(3) it is the "Skeleton Merger" row (trained with ``--augment so3`` it is the augmented row,
with ``--size sprin`` the "w/ SPRIN encoder" row). ``teacher_icp`` is the "w/ ICP" row: the moved
cloud is registered to a canonical training template first (RANSAC on FPFH, then ICP), the
teacher runs in the template's frame and the keypoints are mapped back.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from useek.baselines.registration import RegistrationSettings, register
from useek.evaluation.registry import register_method
from useek.geometry.transforms import apply_transform, invert_transform
from useek.geometry.normalization import normalize_unit_sphere
from useek.geometry.sampling import resample_cloud
from useek.geometry.validation import as_cloud
from useek.runs import load_teacher


class TeacherDetector:
    """Keypoints of a trained teacher: FPS to the trained size, unit-sphere normalisation,
    Skeleton Merger, and keypoints mapped back to the input frame."""

    name = "teacher"

    def __init__(self, run: Path, category: str | None = None, channels: list[int] | None = None) -> None:
        self.model, self.config = load_teacher(run, category)
        self.n_points = int(self.config["n_points"])
        self.channels = channels
        self.run = Path(run)

    def predict(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(keypoints (K,3) in the input frame, weights (K,n), input indices (n,))``: the
        teacher's keypoints, its weights over the ``n`` resampled points and which input points
        those are."""
        P = as_cloud(points, min_points=4)
        idx = resample_cloud(P, self.n_points)
        normed, norm = normalize_unit_sphere(P[idx])
        with torch.no_grad():
            x = torch.from_numpy(normed.astype(np.float32))[None]
            weights, _, _ = self.model.keypoint_weights(x)
            w = weights[0].double().numpy()
        keypoints = norm.invert(w @ normed)
        if self.channels is not None:
            keypoints, w = keypoints[self.channels], w[self.channels]
        return keypoints, w, idx

    def detect(self, points: np.ndarray) -> np.ndarray:
        return self.predict(points)[0]


class TeacherICPDetector:
    """The teacher behind a registration to a canonical template cloud (see the module docstring)."""

    name = "teacher_icp"

    def __init__(self, teacher: TeacherDetector, template: np.ndarray, settings: RegistrationSettings | None = None) -> None:
        self.teacher = teacher
        self.template = as_cloud(template, min_points=8, name="template")
        self.settings = settings or RegistrationSettings()

    def detect(self, points: np.ndarray) -> np.ndarray:
        P = as_cloud(points, min_points=8)
        to_template = register(P, self.template, self.settings).transform
        keypoints = self.teacher.detect(apply_transform(to_template, P))
        return apply_transform(invert_transform(to_template), keypoints)


def template_cloud(data_root: Path, category: str) -> np.ndarray:
    """The canonical template of a category: its first training shape (by model id)."""
    from useek.data.keypointnet import load_category

    shapes = sorted(load_category(data_root, category, split="train", semantic_ids=None).shapes, key=lambda s: s.model_id)
    if not shapes:
        raise ValueError(f"no training shapes of {category!r} under {data_root} to use as the ICP template")
    return shapes[0].points


@register_method("teacher_icp")
def build_teacher_icp(
    category: str, model: str | None = None, channels: list[int] | None = None, data: str | None = None, **_: object
) -> TeacherICPDetector:
    """The teacher run at ``model`` behind RANSAC + ICP registration to the first training shape
    of ``data`` (default: the data root recorded in the teacher run)."""
    teacher = build_teacher(category, model=model, channels=channels)
    from useek.provenance import recorded_path

    root = Path(data) if data is not None else recorded_path(teacher.config["data"]["root"])
    return TeacherICPDetector(teacher, template_cloud(root, category))


@register_method("teacher")
def build_teacher(category: str, model: str | None = None, channels: list[int] | None = None, **_: object) -> TeacherDetector:
    """The teacher run at ``model`` (a run folder), optionally restricted to ``channels`` (pass
    the student's, so teacher and student rows output the same keypoints)."""
    if model is None:
        raise ValueError("method 'teacher' needs --model RUN_DIR (a teacher run folder)")
    return TeacherDetector(Path(model), category=category, channels=channels)
