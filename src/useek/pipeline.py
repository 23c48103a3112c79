"""teacher -> pseudo-labels -> student -> SE(3) evaluation, resumable at every stage.

Each stage writes into its own sub-folder of the run folder; a stage that has finished is
skipped, a training stage interrupted mid-way is resumed from its last epoch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from rich.console import Console

from useek.data.categories import get_category
from useek.training.checkpoints import atomic_write_json
from useek.training.loop import FitConfig, completed_epochs, fit


@dataclass
class PipelineSettings:
    """Everything ``useek pipeline`` needs."""

    data: Path
    category: str
    out: Path
    seed: int = 0
    keypoints: int | None = None
    channels: list[int] | None = None
    teacher_epochs: int = 15
    teacher_points: int = 1024
    teacher_batch: int = 16
    teacher_size: str = "cpu"
    student_epochs: int = 30
    student_batch: int = 8
    student_points: int = 2048
    student_size: str = "cpu"
    student_loss: str = "bce"
    negatives: float = 3.0
    expansion: float = 1.2
    threshold: float = 0.10
    max_steps: int | None = None
    evaluate_split: str = "test"
    progress: bool = True
    extra: dict = field(default_factory=dict)


def _train_stage(task_factory, run_dir: Path, cfg: FitConfig, console: Console, name: str) -> None:
    done = completed_epochs(run_dir)
    if done >= cfg.epochs:
        console.print(f"[green]{name}: finished earlier ({done} epochs), reusing {run_dir}")
        return
    console.print(f"[bold]{name}[/]: {'resuming at epoch ' + str(done + 1) if done else 'training'} -> {run_dir}")
    fit(task_factory(), run_dir, cfg, resume=done > 0)


def run_pipeline(s: PipelineSettings, console: Console | None = None) -> dict:
    """Run every stage (see the module docstring); returns the evaluation summary."""
    from useek.data.keypointnet import load_category
    from useek.evaluation import build_method, evaluate_method
    from useek.models.config import PointNet2Config, SkeletonMergerConfig
    from useek.training.labels import LABELS_META, make_labels, read_json
    from useek.training.student import StudentSettings, StudentTask
    from useek.training.teacher import TeacherSettings, TeacherTask

    console = console or Console()
    cat = get_category(s.category)
    k = s.keypoints or cat.teacher_keypoints
    out = Path(s.out)
    teacher_dir, labels_dir, student_dir, eval_dir = out / "teacher", out / "labels", out / "student", out / "eval"

    if s.teacher_size == "original":
        model_cfg = SkeletonMergerConfig.original(k)
    else:
        model_cfg = SkeletonMergerConfig(num_keypoints=k, encoder=PointNet2Config(num_points=s.teacher_points))
    teacher_settings = TeacherSettings(s.category, k, s.teacher_points, "none", model_cfg)
    _train_stage(
        lambda: TeacherTask(s.data, teacher_settings),
        teacher_dir,
        FitConfig(s.teacher_epochs, s.teacher_batch, 1e-3, seed=s.seed, progress=s.progress, max_steps_per_epoch=s.max_steps),
        console,
        "teacher",
    )

    from useek.training.labels import file_fingerprint

    channels = s.channels
    if channels is None and cat.student_keypoints and cat.student_keypoints < k:
        from useek.training.channels import select_channels

        channels = select_channels(teacher_dir, s.data, cat.student_keypoints)
        console.print(f"channels kept for the student (best on the validation split): {channels}")
    fresh = True
    if (labels_dir / LABELS_META).is_file():
        saved = read_json(labels_dir / LABELS_META, "label description")["settings"]
        fresh = saved.get("teacher_fingerprint") != file_fingerprint(teacher_dir / "model.safetensors") or (
            channels is not None and saved.get("channels") != channels
        )
    if fresh:
        console.print(f"[bold]labels[/] -> {labels_dir}")
        labels = make_labels(teacher_dir, s.data, channels, s.expansion, s.threshold, s.student_points, progress=s.progress)
        labels.save(labels_dir)
    else:
        console.print(f"[green]labels: made earlier from this teacher, reusing {labels_dir}")

    _train_stage(
        lambda: StudentTask(labels_dir, StudentSettings(s.student_loss, s.negatives, s.student_size)),
        student_dir,
        FitConfig(s.student_epochs, s.student_batch, 1e-3, seed=s.seed, progress=s.progress, max_steps_per_epoch=s.max_steps),
        console,
        "student",
    )

    shapes = list(load_category(s.data, s.category, split=s.evaluate_split).shapes)
    summary = {"settings": {k2: str(v) if isinstance(v, Path) else v for k2, v in asdict(s).items()}, "results": []}
    kept = read_json(labels_dir / LABELS_META, "label description")["settings"]["channels"]
    summary["channels"] = kept
    rows = [
        ("useek", {"model": str(student_dir)}, True),
        ("teacher", {"model": str(teacher_dir), "channels": kept}, True),
        ("teacher", {"model": str(teacher_dir), "channels": kept}, False),
        ("iss", {"k": len(kept)}, True),
    ]
    for method, options, transform in rows:
        detector = build_method(method, s.category, **options)
        result = evaluate_method(detector, shapes, s.category, s.evaluate_split, s.seed, transform, progress=s.progress)
        name = f"{method}{'' if transform else '_canonical'}"
        result.save(eval_dir / name)
        summary["results"].append({"row": name, **result.metrics()})
        console.print(f"  {name:18s} mIoU {100 * result.miou:5.1f}%  DAS {100 * result.das:5.1f}%")
    atomic_write_json(out / "summary.json", summary)
    return summary


__all__ = ["PipelineSettings", "run_pipeline"]
