"""The rows of the paper's keypoint table as data: one :class:`BenchmarkRow` per row.

Each row says what it is (key, label), what the paper reports for it, which model it needs
trained beside the pipeline's teacher, labels and student, and how it is evaluated (registry
method, which run, under SE(3) or on canonical clouds). Training
(:func:`useek.benchmark.keypoints.train_category`), evaluation
(:func:`useek.benchmark.keypoints.row_methods`) and the report
(:mod:`useek.evaluation.report`) all read :data:`KEYPOINT_ROWS`; nothing else lists rows.

Pure data: this module imports nothing heavy, so the report can read it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

__all__ = ["KEYPOINT_ROWS", "PAPER_MIOU", "ROWS", "ROW_LABELS", "BenchmarkRow", "ExtraRun"]


@dataclass(frozen=True)
class ExtraRun:
    """A model a row needs trained besides the pipeline's teacher, labels and student.

    Attributes:
        folder: its run folder under ``<runs>/<category>/`` (also its name among the trained runs).
        title: its name in progress messages and the report's timings.
        stage: ``"teacher"`` (trained on the data) or ``"student"`` (trained on the pipeline's labels).
        encoder: teacher encoder size; ``None``: :class:`~useek.pipeline.PipelineSettings`'s.
        augment: teacher training augmentation (``"none"``, ``"so3"``).
        loss: student loss; ``None``: :class:`~useek.pipeline.PipelineSettings`'s.
    """

    folder: str
    title: str
    stage: Literal["teacher", "student"]
    encoder: str | None = None
    augment: str = "none"
    loss: str | None = None


@dataclass(frozen=True)
class BenchmarkRow:
    """One row of the keypoint table.

    Attributes:
        key: the row's name in settings, results and file names.
        label: its label in the report.
        paper_miou: the paper's mIoU (%) under SE(3), per category.
        method: the evaluation registry's method (:func:`useek.evaluation.registry.build_method`).
        model: the run it evaluates: ``"teacher"`` or ``"student"`` (the pipeline's), ``None``
            (a method without a model, ISS), or ``train.folder`` when ``train`` is set.
        train: the extra run the row needs trained, or ``None``.
        transformed: evaluated under random SE(3) transforms (``False``: canonical clouds).
        baseline: a baseline that the report compares USEEK against.
        with_data: the method needs the data root (ICP registers against training shapes).
    """

    key: str
    label: str
    paper_miou: Mapping[str, float]
    method: str
    model: str | None = "teacher"
    train: ExtraRun | None = None
    transformed: bool = True
    baseline: bool = True
    with_data: bool = False

    def __post_init__(self) -> None:
        if self.train is not None and self.model != self.train.folder:
            raise ValueError(f"row {self.key!r}: model must be its extra run {self.train.folder!r}, got {self.model!r}")

    @property
    def evaluates_teacher(self) -> bool:
        """The row evaluates a teacher run (so it reports the teacher channels kept for it)."""
        return self.model == "teacher" or (self.train is not None and self.train.stage == "teacher")


def _paper(airplane: float, chair: float, guitar: float, knife: float) -> dict[str, float]:
    return {"airplane": airplane, "chair": chair, "guitar": guitar, "knife": knife}


_AUGMENTED = ExtraRun("teacher_so3", "teacher w/ augmentation", "teacher", augment="so3")
_SPRIN = ExtraRun("teacher_sprin", "teacher w/ SPRIN encoder", "teacher", encoder="sprin")
_KL = ExtraRun("student_kl", "student w/ KL", "student", loss="kl")

#: The paper's table (mIoU %, SE(3) KeypointNet), in table order.
KEYPOINT_ROWS: tuple[BenchmarkRow, ...] = (
    BenchmarkRow("iss", "ISS", _paper(31.9, 9.9, 34.6, 35.8), "iss", model=None),
    BenchmarkRow("skeleton_merger", "Skeleton Merger", _paper(19.9, 10.7, 24.2, 18.8), "teacher"),
    BenchmarkRow("skeleton_merger_aug", "... w/ data augmentation", _paper(14.0, 7.3, 10.9, 21.2), "teacher", _AUGMENTED.folder, _AUGMENTED),
    BenchmarkRow("skeleton_merger_icp", "... w/ ICP", _paper(22.2, 10.0, 25.8, 17.2), "teacher_icp", with_data=True),
    BenchmarkRow("skeleton_merger_sprin", "... w/ SPRIN encoder", _paper(74.7, 18.4, 41.1, 45.6), "teacher", _SPRIN.folder, _SPRIN),
    BenchmarkRow("useek_kl", "USEEK w/ KL divergence", _paper(55.7, 40.1, 64.9, 17.0), "useek", _KL.folder, _KL),
    BenchmarkRow("useek", "USEEK", _paper(85.5, 53.8, 70.2, 60.3), "useek", "student", baseline=False),
    BenchmarkRow(
        "teacher_canonical", "Teacher on canonical clouds (no transform)", _paper(87.0, 65.3, 71.1, 40.3), "teacher",
        transformed=False, baseline=False,
    ),
)

#: The rows by key.
ROWS: dict[str, BenchmarkRow] = {row.key: row for row in KEYPOINT_ROWS}
#: Views of the table as recorded in ``results.json`` (``paper_miou``, ``row_labels``).
PAPER_MIOU: dict[str, dict[str, float]] = {row.key: dict(row.paper_miou) for row in KEYPOINT_ROWS}
ROW_LABELS: dict[str, str] = {row.key: row.label for row in KEYPOINT_ROWS}
