"""Tiny teacher and student tasks shared by the DDP worker and its test."""

from __future__ import annotations

from pathlib import Path

from useek.models.config import PointNet2Config, SetAbstractionConfig, SkeletonMergerConfig
from useek.training.student import StudentSettings, StudentTask
from useek.training.teacher import TeacherSettings, TeacherTask

N_POINTS = 256


def tiny_teacher_settings(k: int = 4) -> TeacherSettings:
    encoder = PointNet2Config(
        levels=(
            SetAbstractionConfig(64, (0.2,), (16,), ((16, 32),)),
            SetAbstractionConfig(16, (0.5,), (16,), ((32, 64),)),
        ),
        fp_mlps=((64,), (32,)),
        num_points=N_POINTS,
    )
    model = SkeletonMergerConfig(num_keypoints=k, encoder=encoder, head_hidden=(32,), activation_mlp=(32,), skeleton_samples=16)
    return TeacherSettings("airplane", k, N_POINTS, "none", model)


def build_task(kind: str, path: Path):
    """``teacher``: ``path`` is a data root; ``student``: ``path`` is a label folder."""
    if kind == "teacher":
        return TeacherTask(path, tiny_teacher_settings())
    return StudentTask(path, StudentSettings(size="tiny"))
