"""teacher -> pseudo-labels -> student -> SE(3) evaluation, resumable at every stage.

Each stage writes into its own sub-folder of the run folder; a stage that has finished is
skipped, a training stage interrupted mid-way is resumed from its last epoch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path

from rich.console import Console

from useek.checks import check_fields
from useek.provenance import portable_path
from useek.data.categories import Category, resolve_category, save_category
from useek.training.checkpoints import atomic_write_json
from useek.training.loop import FitConfig, completed_epochs, fit

CHANNELS_FILE = "channels.json"
"""``OUT/channels.json``: which teacher run labelled the student, and which of its channels it kept."""


@dataclass
class PipelineSettings:
    """Everything ``useek pipeline`` needs."""

    data: Path
    category: str
    out: Path
    seed: int = 0
    keypoints: int | None = None
    eval_ids: list[int] | None = None
    channels: list[int] | None = None
    teacher_epochs: int = 15
    teacher_points: int = 1024
    teacher_batch: int = 16
    teacher_size: str = "cpu"
    teacher_seeds: int = 3  # seed variance dominates the teacher (docs/results/teacher/diagnosis)
    teacher_restarts: int = 2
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
    objects: Path | None = None  # a folder of the user's objects, written as a root at ``data`` first
    align: str = "none"
    teacher_lr: float = 1e-3
    student_lr: float = 1e-3
    executor: str = "local"  # where the teacher seeds train (useek.executors): local or ray
    seed_workers: int = 1  # teacher seeds trained at once (each with the process's own threads)
    ray_address: str | None = None
    seed_threads: int = 1  # torch threads of each teacher seed's job

    def __post_init__(self) -> None:
        check_fields(self)
        from useek.executors import EXECUTORS

        if self.executor not in EXECUTORS:
            raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        if self.seed_workers < 1 or self.seed_threads < 1:
            raise ValueError(f"seed_workers and seed_threads must be positive, got {self.seed_workers} and {self.seed_threads}")

    def fit_config(self, stage: str, epochs: int | None = None) -> FitConfig:
        """The optimisation settings of the ``"teacher"`` or ``"student"`` stage; ``epochs``
        replaces the stage's epoch count (the benchmark's shorter ablation students)."""
        if stage not in ("teacher", "student"):
            raise ValueError(f"stage must be 'teacher' or 'student', got {stage!r}")
        epochs = getattr(self, f"{stage}_epochs") if epochs is None else epochs
        batch, lr = getattr(self, f"{stage}_batch"), getattr(self, f"{stage}_lr")
        return FitConfig(epochs, batch, lr, seed=self.seed, progress=self.progress, max_steps_per_epoch=self.max_steps)


def _train_stage(task_factory, run_dir: Path, cfg: FitConfig, console: Console, name: str) -> None:
    """Train, resume or reuse the run in ``run_dir``. A run made from other inputs than this
    stage's (e.g. a student whose labels were remade from another teacher) is not reused: it is
    moved aside to ``<run_dir>.stale`` and the stage trains afresh."""
    import shutil

    from useek.training.loop import run_matches

    done = completed_epochs(run_dir)
    task = None
    if done:
        task = task_factory()
        if not run_matches(run_dir, task, cfg):
            stale = run_dir.with_name(run_dir.name + ".stale")
            shutil.rmtree(stale, ignore_errors=True)
            run_dir.rename(stale)
            console.print(f"[yellow]{name}: {run_dir} was trained from other inputs; moved to {stale}, training afresh")
            done = 0
    if done >= cfg.epochs:
        console.print(f"[green]{name}: finished earlier ({done} epochs), reusing {run_dir}")
        return
    console.print(f"[bold]{name}[/]: {'resuming at epoch ' + str(done + 1) if done else 'training'} -> {run_dir}")
    fit(task if task is not None else task_factory(), run_dir, cfg, resume=done > 0)


@dataclass(frozen=True)
class PipelineModels:
    """Where the trained stages of a pipeline run are, and the teacher channels kept."""

    teacher: Path
    labels: Path
    student: Path
    channels: list[int]


def train_teacher_stage(
    data: Path, category: str, run_dir: Path, k: int, size: str, n_points: int, augment: str, fit_cfg: FitConfig, console: Console, name: str = "teacher"
) -> Path:
    """Train (or resume, or reuse) one teacher run; returns ``run_dir``."""
    from useek.training.teacher import TeacherSettings, TeacherTask, teacher_model_config

    settings = TeacherSettings(category, k, n_points, augment, teacher_model_config(k, size, n_points))
    _train_stage(lambda: TeacherTask(data, settings), run_dir, fit_cfg, console, name)
    return run_dir


def train_student_stage(
    labels_dir: Path, run_dir: Path, loss: str, negatives: float, size: str, fit_cfg: FitConfig, console: Console, name: str = "student"
) -> Path:
    """Train (or resume, or reuse) one student run on a label set; returns ``run_dir``."""
    from useek.training.student import StudentSettings, StudentTask

    _train_stage(lambda: StudentTask(labels_dir, StudentSettings(loss, negatives, size)), run_dir, fit_cfg, console, name)
    return run_dir


def labels_stage(
    teacher_dir: Path,
    data: Path,
    labels_dir: Path,
    channels: list[int] | None,
    expansion: float,
    threshold: float,
    n_points: int,
    console: Console,
    progress: bool = True,
) -> Path:
    """Make the pseudo-labels, or reuse those in ``labels_dir`` when they were made from this
    teacher (its weights' fingerprint), from the same data (the clouds' fingerprint, not the
    folder's path) and with the same channels, expansion, threshold and cloud size."""
    from useek.training.labels import LABELS_META, file_fingerprint, labels_data_fingerprint, make_labels, read_json

    if (labels_dir / LABELS_META).is_file():
        saved = read_json(labels_dir / LABELS_META, "label description")["settings"]
        same = (
            saved.get("teacher_fingerprint") == file_fingerprint(teacher_dir / "model.safetensors")
            and saved.get("n_points") == n_points
            and bool(saved.get("category"))
            and saved.get("data_fingerprint") == labels_data_fingerprint(data, saved["category"], n_points)
            and (channels is None or saved.get("channels") == channels)
            and saved.get("expansion") == expansion
            and saved.get("threshold") == threshold
            and saved.get("n_points") == n_points
        )
        if same:
            console.print(f"[green]labels: made earlier from this teacher, reusing {labels_dir}")
            return labels_dir
    console.print(f"[bold]labels[/] -> {labels_dir}")
    make_labels(teacher_dir, data, channels, expansion, threshold, n_points, progress=progress).save(labels_dir)
    return labels_dir


def _teacher_seed_job(
    data: Path, category: str, run: Path, k: int, size: str, n_points: int, fit_cfg: FitConfig, name: str, console: Console | None = None
) -> str:
    """One teacher seed as an independent job (:mod:`useek.executors`): its run folder. A fresh
    worker process learns a category read from ``data``'s annotations here."""
    resolve_category(category, data)
    train_teacher_stage(data, category, run, k, size, n_points, "none", fit_cfg, console or Console(), name)
    return str(run)


def teacher_candidates_stage(s: PipelineSettings, k: int, console: Console) -> Path:
    """Train the teacher seeds of :mod:`useek.training.teacher_selection` (``OUT/teacher`` with
    ``s.seed``, ``OUT/teacher_seed<N>`` for the others; finished ones are reused), choose one,
    write ``OUT/teacher_selection.json``; returns the chosen run folder. The seeds wanted at a
    time (all of them at first, then one more per collapse) are independent jobs on
    ``s.executor`` with ``s.seed_workers`` workers; each seed's training is seeded by the seed
    alone, so the choice does not depend on the backend."""
    from useek.executors import Job, make_executor, values
    from useek.training.teacher_selection import SELECTION_FILE, TeacherCandidate, choose_teacher, seeds_wanted

    out = Path(s.out)
    candidates: list[TeacherCandidate] = []

    def run_of(seed: int) -> Path:
        return out / ("teacher" if seed == s.seed else f"teacher_seed{seed}")

    def name_of(seed: int) -> str:
        return "teacher" if seed == s.seed else f"teacher (seed {seed})"

    with make_executor(s.executor, s.seed_workers, s.ray_address) as pool:
        while batch := seeds_wanted(s.seed, s.teacher_seeds, s.teacher_restarts, candidates):
            args = {seed: (s.data, s.category, run_of(seed), k, s.teacher_size, s.teacher_points, replace(s.fit_config("teacher"), seed=seed), name_of(seed)) for seed in batch}
            if s.executor == "local" and s.seed_workers == 1:  # in this process, one after another, with the process's threads (as before jobs existed)
                for seed in batch:
                    _teacher_seed_job(*args[seed], console=console)
            else:
                values([Job(f"teacher seed {seed}", _teacher_seed_job, args[seed], threads=s.seed_threads) for seed in batch], pool, "teacher seeds")
            for seed in batch:
                candidates.append(TeacherCandidate.from_run(seed, run_of(seed)))
                c = candidates[-1]
                if c.collapsed:
                    console.print(f"[yellow]{name_of(seed)}: two channels collapsed onto one part (separation {c.separation:.3f}); another seed follows")
    if len(candidates) == 1:
        return out / "teacher"
    chosen = choose_teacher(candidates)
    console.print(f"teacher kept: seed {chosen.seed} ({Path(chosen.run).name}) of {[c.seed for c in candidates]}")
    atomic_write_json(
        out / SELECTION_FILE,
        {"chosen": Path(chosen.run).name, "candidates": [{**c.to_dict(), "run": Path(c.run).name} for c in candidates]},
    )
    return Path(chosen.run)


def kept_channels(teacher_dir: Path, data: Path, category: str | Category, k: int, channels: list[int] | None = None) -> list[int] | None:
    """``channels`` if given; else the category's ``student_keypoints`` best channels on the
    validation split when it keeps fewer than ``k``; else None (all)."""
    cat = category if isinstance(category, Category) else resolve_category(category, data)
    if channels is None and cat.student_keypoints and cat.student_keypoints < k:
        from useek.training.channels import select_channels

        return select_channels(teacher_dir, data, cat.student_keypoints)
    return channels


def objects_stage(s: PipelineSettings, console: Console) -> None:
    """With ``s.objects``: write its objects as a KeypointNet-format root at ``s.data``
    (:func:`useek.data.objects_folder.build_objects_root`), or reuse the one written there from the
    same files (a content fingerprint: names, sizes, hashes) with the same settings."""
    from useek.data.objects_folder import build_objects_root, objects_root_is_current

    if objects_root_is_current(s.data, s.objects, s.student_points, s.align, s.seed, s.keypoints):
        console.print(f"[green]objects: written earlier from the same files of {s.objects}, reusing {s.data}")
        return
    console.print(f"[bold]objects[/] {s.objects} -> {s.data}")
    root = build_objects_root(s.objects, s.category, s.data, s.student_points, s.align, s.seed, keypoints=s.keypoints, progress=s.progress)
    console.print(f"  {sum(len(v) for v in root.splits.values())} objects: " + ", ".join(f"{k} {len(v)}" for k, v in root.splits.items()))


def pipeline_category(s: PipelineSettings) -> Category:
    """The run's category (registry, or read from the data root), with ``--eval-ids`` and
    ``--keypoints`` applied; written to ``OUT/category.json``."""
    cat = resolve_category(s.category, s.data, s.eval_ids, s.keypoints)
    Path(s.out).mkdir(parents=True, exist_ok=True)
    save_category(cat, s.out)
    return cat


def train_pipeline_models(s: PipelineSettings, console: Console | None = None) -> PipelineModels:
    """The teacher, label and student stages of the pipeline (each skipped when finished)."""
    from useek.training.labels import LABELS_META, read_json

    console = console or Console()
    if s.objects is not None:
        objects_stage(s, console)
    cat = pipeline_category(s)
    k = cat.teacher_keypoints
    out = Path(s.out)
    labels_dir, student_dir = out / "labels", out / "student"
    teacher_dir = teacher_candidates_stage(s, k, console)

    channels = kept_channels(teacher_dir, s.data, cat, k, s.channels)
    if channels is not None and channels != s.channels:
        console.print(f"channels kept for the student (best on the validation split): {channels}")
    kept_list = channels if channels is not None else list(range(k))
    atomic_write_json(out / CHANNELS_FILE, {"teacher": teacher_dir.name, "channels": kept_list})
    labels_stage(teacher_dir, s.data, labels_dir, channels, s.expansion, s.threshold, s.student_points, console, s.progress)

    train_student_stage(labels_dir, student_dir, s.student_loss, s.negatives, s.student_size, s.fit_config("student"), console)
    kept = read_json(labels_dir / LABELS_META, "label description")["settings"]["channels"]
    return PipelineModels(teacher_dir, labels_dir, student_dir, list(kept))


def run_pipeline(s: PipelineSettings, console: Console | None = None) -> dict:
    """Run every stage (see the module docstring); returns the evaluation summary."""
    from useek.data.keypointnet import load_category
    from useek.evaluation import build_method, evaluate_method

    console = console or Console()
    models = train_pipeline_models(s, console)
    cat = pipeline_category(s)
    eval_dir = Path(s.out) / "eval"
    if not cat.eval_semantic_ids:
        return _label_free_summary(s, cat, models, console)
    shapes = list(load_category(s.data, cat.name, split=s.evaluate_split, semantic_ids=cat.eval_semantic_ids).shapes)
    summary = {**_summary_head(s, cat, models), "results": []}
    kept = models.channels
    rows = [
        ("useek", {"model": str(models.student)}, True),
        ("teacher", {"model": str(models.teacher), "channels": kept}, True),
        ("teacher", {"model": str(models.teacher), "channels": kept}, False),
        ("iss", {"k": len(kept)}, True),
    ]
    for method, options, transform in rows:
        detector = build_method(method, cat.name, **options)
        result = evaluate_method(detector, shapes, cat.name, s.evaluate_split, s.seed, transform, progress=s.progress)
        name = f"{method}{'' if transform else '_canonical'}"
        result.save(eval_dir / name)
        summary["results"].append({"row": name, **result.metrics()})
        console.print(f"  {name:18s} mIoU {100 * result.miou:5.1f}%  DAS {100 * result.das:5.1f}%")
    atomic_write_json(Path(s.out) / "summary.json", summary)
    return summary


def _summary_head(s: PipelineSettings, cat: Category, models: PipelineModels) -> dict:
    """What every ``summary.json`` starts with: the settings (paths portable), the kept channels
    and the category."""
    return {
        "settings": {k: portable_path(v) if isinstance(v, Path) else v for k, v in asdict(s).items()},
        "channels": models.channels,
        "category": {"name": cat.name, "class_id": cat.class_id, "eval_semantic_ids": list(cat.eval_semantic_ids), "teacher_keypoints": cat.teacher_keypoints},
    }


def _label_free_summary(s: PipelineSettings, cat: Category, models: PipelineModels, console: Console) -> dict:
    """The evaluation of a category without annotations (:mod:`useek.evaluation.label_free`)."""
    from useek.data.keypointnet import load_category
    from useek.evaluation import build_method
    from useek.evaluation.label_free import label_free_metrics

    train = list(load_category(s.data, cat.name, split="train", semantic_ids=None).shapes)
    test = list(load_category(s.data, cat.name, split=s.evaluate_split, semantic_ids=None).shapes)
    summary = {**_summary_head(s, cat, models), "label_free": []}
    for method, options in (("useek", {"model": str(models.student)}), ("teacher", {"model": str(models.teacher), "channels": models.channels})):
        result = label_free_metrics(build_method(method, cat.name, **options), train, test, s.seed).to_dict()
        summary["label_free"].append(result)
        console.print(
            f"  {method:8s} equivariance error {100 * result['equivariance_error']:6.2f} % of the diagonal, "
            f"channel consistency {100 * result['mean_consistency']:5.1f} % (mean distance from the channel's mean position)"
        )
    atomic_write_json(Path(s.out) / "summary.json", summary)
    return summary


__all__ = ["CHANNELS_FILE", "objects_stage", "PipelineModels", "teacher_candidates_stage", "PipelineSettings", "kept_channels", "pipeline_category", "labels_stage", "run_pipeline", "train_pipeline_models", "train_student_stage", "train_teacher_stage"]
