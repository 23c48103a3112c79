"""``useek benchmark keypoints``: the paper's keypoint table, reproduced end to end.

For every category it finds the data (real KeypointNet clouds where the data root holds enough
of them, our procedural set otherwise, generated when absent), trains what is missing (the
pipeline's teacher, labels and student, plus the augmented teacher, the SPRIN-encoder teacher
and the KL student; every stage resumable and reused when finished), evaluates every row of the
paper's table with the same seeded SE(3) transforms, runs the inference-time ablations and the
real-airplane transfer check, and writes the report (:mod:`useek.evaluation.report`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import MISSING, asdict, dataclass, field, fields
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from useek.benchmark.rows import KEYPOINT_ROWS, PAPER_MIOU, ROW_LABELS, ROWS, BenchmarkRow
from useek.checks import check_fields
from useek.provenance import portable_path
from useek.data.categories import get_category
from useek.data.keypointnet import count_shapes
from useek.evaluation.protocol import EvaluationResult, evaluate_method
from useek.evaluation.registry import KeypointMethod, build_method
from useek.executors import Executor
from useek.geometry.sampling import resample_cloud
from useek.io import read_json
from useek.pipeline import (
    PipelineSettings,
    kept_channels,
    train_pipeline_models,
    train_student_stage,
    train_teacher_stage,
)

_PIPELINE_DEFAULTS: dict[str, Any] = {f.name: f.default for f in fields(PipelineSettings) if f.default is not MISSING}

#: Inference-time ablations of USEEK: input points and NMS radius.
POINT_COUNTS = (512, 1024, 2048)
NMS_RADII = (0.0, 0.075, 0.15, 0.3)

#: Training ablations of USEEK: name -> (negative factor, label threshold, label expansion);
#: the baseline is the pipeline's default.
TRAINING_ABLATIONS: dict[str, tuple[float, float, float]] = {
    "baseline": (_PIPELINE_DEFAULTS["negatives"], _PIPELINE_DEFAULTS["threshold"], _PIPELINE_DEFAULTS["expansion"]),
    "negatives 1": (1.0, 0.10, 1.2),
    "negatives 10": (10.0, 0.10, 1.2),
    "threshold 0.05": (3.0, 0.05, 1.2),
    "threshold 0.20": (3.0, 0.20, 1.2),
    "expansion 1.0": (3.0, 0.10, 1.0),
    "expansion 1.4": (3.0, 0.10, 1.4),
}

#: A category whose real clouds number at least this many train shapes is benchmarked on them.
MIN_REAL_TRAIN = 100


@dataclass
class KeypointBenchmarkSettings:
    """Everything ``useek benchmark keypoints`` needs (see the CLI for the meaning of each)."""

    data: Path
    categories: list[str]
    out: Path
    runs: Path = Path("runs/benchmark")
    procedural: Path = Path("data/procedural")
    procedural_count: int = 1000
    seed: int = 0
    teacher_epochs: int = 15
    student_epochs: int = 12
    rows: list[str] = field(default_factory=lambda: list(ROW_LABELS))
    ablations: bool = True
    training_ablations: list[str] = field(default_factory=list)  # categories
    training_ablation_variants: list[str] = field(default_factory=lambda: list(TRAINING_ABLATIONS))
    training_ablation_epochs: int = 6
    real_airplanes: bool = True
    test_limit: int | None = None
    max_steps: int | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        check_fields(self)
        for c in self.categories:
            get_category(c)
        unknown = [r for r in self.rows if r not in ROWS]
        if unknown:
            raise ValueError(f"unknown rows {unknown}; known: {', '.join(ROWS)}")
        unknown = [v for v in self.training_ablation_variants if v not in TRAINING_ABLATIONS]
        if unknown:
            raise ValueError(f"unknown training ablations {unknown}; known: {', '.join(TRAINING_ABLATIONS)}")
        missing = [c for c in self.training_ablations if c not in self.categories]
        if missing:
            raise ValueError(f"training ablations for {missing}, which are not benchmarked categories")
        if not self.categories:
            raise ValueError("no categories to benchmark")


@dataclass(frozen=True)
class DataSource:
    """Where a category's data is and whether it is real KeypointNet or procedural."""

    root: Path
    kind: str  # "real" or "procedural"


def resolve_data(category: str, data: Path, procedural: Path, count: int, seed: int, progress: bool = True) -> DataSource:
    """Real data when ``data`` holds at least :data:`MIN_REAL_TRAIN` train clouds of the category;
    otherwise the procedural set under ``procedural``, generated (``count`` shapes, ``seed``)
    when it lacks one."""
    if count_shapes(Path(data), category, "train") >= MIN_REAL_TRAIN:
        return DataSource(Path(data), "real")
    if not get_category(category).procedural:
        raise ValueError(f"{data} holds too few {category} clouds and there is no procedural {category} generator")
    if count_shapes(Path(procedural), category, "train") == 0:
        from useek.data.synthetic.dataset import generate_dataset

        generate_dataset(category, count, Path(procedural), seed=seed, progress=progress)
    return DataSource(Path(procedural), "procedural")


class ResampledMethod:
    """A method fed with its input reduced to ``n`` points by deterministic FPS (the
    input-density ablation)."""

    def __init__(self, method: KeypointMethod, n: int) -> None:
        self.method, self.n = method, int(n)
        self.name = f"{method.name}@{n}"

    def detect(self, points: np.ndarray) -> np.ndarray:
        P = np.asarray(points, dtype=np.float64)
        return self.method.detect(P[resample_cloud(P, self.n)] if P.shape[0] > self.n else P)


@dataclass
class CategoryModels:
    """The trained runs of one category and the teacher channels each teacher run reports.

    ``extra`` and ``extra_channels`` are keyed by :attr:`~useek.benchmark.rows.ExtraRun.folder`.
    """

    teacher: Path
    student: Path
    channels: list[int]
    labels: Path | None = None
    extra: dict[str, Path] = field(default_factory=dict)
    extra_channels: dict[str, list[int] | None] = field(default_factory=dict)
    stage_seconds: dict[str, float] = field(default_factory=dict)

    def run(self, name: str) -> Path:
        """The run called ``name``: ``"teacher"``, ``"student"`` or an extra run's folder."""
        runs = {"teacher": self.teacher, "student": self.student, **self.extra}
        if name not in runs:
            raise KeyError(f"no {name!r} run was trained (trained: {', '.join(runs)})")
        return runs[name]

    def channels_of(self, name: str) -> list[int] | None:
        """The teacher channels reported for the teacher run ``name``."""
        return self.channels if name == "teacher" else self.extra_channels[name]


def recorded_training_seconds(run: Path) -> float:
    """Sum of the epoch times recorded in a run's ``log.csv`` (0 when absent)."""
    log = Path(run) / "log.csv"
    if not log.is_file():
        return 0.0
    lines = log.read_text().strip().splitlines()
    if len(lines) < 2:
        return 0.0
    col = lines[0].split(",").index("seconds")
    return float(sum(float(line.split(",")[col]) for line in lines[1:]))


def pipeline_settings(s: KeypointBenchmarkSettings, category: str, source: DataSource) -> PipelineSettings:
    """The pipeline run of ``category`` that the benchmark trains (the other settings are the
    pipeline's defaults)."""
    return PipelineSettings(
        data=source.root,
        category=category,
        out=Path(s.runs) / category,
        seed=s.seed,
        teacher_epochs=s.teacher_epochs,
        student_epochs=s.student_epochs,
        max_steps=s.max_steps,
        progress=s.progress,
    )


def train_category(s: KeypointBenchmarkSettings, category: str, source: DataSource, console: Console) -> CategoryModels:
    """Train (or reuse) the pipeline's runs and every extra run the requested rows need."""
    pipe = pipeline_settings(s, category, source)
    timings: dict[str, float] = {}
    start = time.perf_counter()
    base = train_pipeline_models(pipe, console)
    timings["teacher + labels + student (this run)"] = time.perf_counter() - start
    models = CategoryModels(base.teacher, base.student, base.channels, base.labels, stage_seconds=timings)
    k = get_category(category).teacher_keypoints
    extras = {row.train.folder: row.train for row in KEYPOINT_ROWS if row.key in s.rows and row.train is not None}
    for folder, extra in extras.items():
        start = time.perf_counter()
        run_dir = Path(pipe.out) / folder
        if extra.stage == "teacher":
            encoder = extra.encoder or pipe.teacher_size
            fit = pipe.fit_config("teacher")
            train_teacher_stage(source.root, category, run_dir, k, encoder, pipe.teacher_points, extra.augment, fit, console, extra.title)
            models.extra_channels[folder] = kept_channels(run_dir, source.root, category, k)
        else:
            loss = extra.loss or pipe.student_loss
            train_student_stage(base.labels, run_dir, loss, pipe.negatives, pipe.student_size, pipe.fit_config("student"), console, extra.title)
        models.extra[folder] = run_dir
        timings[f"{extra.title} (this run)"] = time.perf_counter() - start
    recorded = {"teacher": models.teacher, "student": models.student, **{extras[f].title: run for f, run in models.extra.items()}}
    for name, run in recorded.items():
        timings[f"{name} (recorded training)"] = recorded_training_seconds(run)
    from useek.training.teacher_selection import teacher_seed_runs

    seeds = teacher_seed_runs(Path(pipe.out))
    if len(seeds) > 1:
        timings[f"teacher, all {len(seeds)} seeds (recorded training)"] = sum(recorded_training_seconds(run) for run in seeds)
    return models



def row_method(row: BenchmarkRow, category: str, models: CategoryModels, source: DataSource) -> KeypointMethod:
    """The method that evaluates ``row`` on ``category`` with the trained ``models``."""
    options: dict[str, Any] = {"k": len(models.channels)} if row.model is None else {"model": str(models.run(row.model))}
    if row.evaluates_teacher:
        options["channels"] = models.channels_of(row.model)
    if row.with_data:
        options["data"] = str(source.root)
    return build_method(row.method, category, **options)


def row_methods(
    category: str, models: CategoryModels, source: DataSource, rows: list[str]
) -> list[tuple[str, Callable[[], KeypointMethod], bool]]:
    """``(row key, method factory, transformed)`` for every requested row, in ``rows`` order."""
    return [(r, partial(row_method, ROWS[r], category, models, source), ROWS[r].transformed) for r in rows]


def _test_shapes(root: Path, category: str, split: str, limit: int | None) -> list:
    from useek.data.keypointnet import load_category

    shapes = list(load_category(root, category, split=split).shapes)
    return shapes[:limit] if limit is not None else shapes


def _evaluate(method: KeypointMethod, shapes: list, category: str, split: str, s: KeypointBenchmarkSettings, transform: bool, out: Path) -> dict[str, Any]:
    result: EvaluationResult = evaluate_method(method, shapes, category, split, s.seed, transform, progress=s.progress)
    result.save(out)
    return result.metrics()


def benchmark_category(s: KeypointBenchmarkSettings, category: str, console: Console | None = None) -> tuple[dict[str, Any], list, dict[str, float]]:
    """One category of the benchmark, an independent job (:mod:`useek.executors`): its data,
    its training (what ``s.runs`` lacks), every row's evaluation and the ablations. Returns the
    category's results entry, its qualitative panels and its timings."""
    from useek.io import read_json
    from useek.training.teacher_selection import SELECTION_FILE

    console = console or Console()
    out = Path(s.out)
    console.rule(f"[bold]{category}")
    t0 = time.perf_counter()
    source = resolve_data(category, s.data, s.procedural, s.procedural_count, s.seed, s.progress)
    t_data = time.perf_counter() - t0
    models = train_category(s, category, source, console)
    t_train = time.perf_counter() - t0 - t_data
    shapes = _test_shapes(source.root, category, "test", s.test_limit)
    cat_out = out / "categories" / category
    entry: dict[str, Any] = {
        "data": source.kind,
        "data_root": str(source.root),
        "n_test": len(shapes),
        "channels": models.channels,
        "rows": {},
        "stage_seconds": models.stage_seconds,
    }
    selection = Path(s.runs) / category / SELECTION_FILE
    if selection.is_file():
        entry["teacher_selection"] = read_json(selection)
    eval_start = time.perf_counter()
    for row, factory, transform in row_methods(category, models, source, s.rows):
        metrics = _evaluate(factory(), shapes, category, "test", s, transform, cat_out / row)
        entry["rows"][row] = metrics
        console.print(
            f"  {ROWS[row].label:44s} mIoU {100 * metrics['miou']:5.1f}%  DAS {100 * metrics['das']:5.1f}%  "
            f"{1000 * metrics['seconds_per_cloud']:7.1f} ms/cloud"
        )
    entry["evaluation_seconds"] = time.perf_counter() - eval_start
    if s.ablations:
        entry["ablations"] = _ablations(category, models, shapes, s, cat_out / "ablations", console)
    if category in s.training_ablations:
        entry["training_ablations"] = _training_ablations(category, source, models, shapes, s, cat_out / "training_ablations", console)
    panels = _panels(shapes, cat_out / "useek" / "predictions.npz") if "useek" in s.rows else []
    timings = {"data": t_data, "training (this run)": t_train, "evaluation": entry["evaluation_seconds"], "total": time.perf_counter() - t0}
    return entry, panels, timings


def run_keypoint_benchmark(
    s: KeypointBenchmarkSettings, console: Console | None = None, command: str = "", executor: Executor | None = None, threads: int = 1,
) -> dict[str, Any]:
    """Train what is missing, evaluate every row, write the report; returns ``results.json``'s
    contents. Each category is one job (:func:`benchmark_category`) on ``executor`` (default: one
    after another in this process), with ``threads`` threads; results are gathered by category,
    in the settings' order."""
    from useek import __version__
    from useek.evaluation.report import write_keypoint_report
    from useek.executors import Job, values
    from useek.provenance import code_version

    console = console or Console()
    out = Path(s.out)
    started = time.perf_counter()
    results: dict[str, Any] = {
        "command": command,
        "settings": {k: portable_path(v) if isinstance(v, Path) else v for k, v in asdict(s).items()},
        "code_version": code_version(),
        "package_version": __version__,
        "paper_miou": PAPER_MIOU,
        "row_labels": ROW_LABELS,
        "categories": {},
        "timings_seconds": {},
    }
    qualitative: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    here = executor is None  # in this process, the console reports
    outcomes = values([Job(c, benchmark_category, (s, c, console) if here else (s, c), threads=threads) for c in s.categories], executor, "benchmark categories")
    for category in s.categories:
        entry, panels, timings = outcomes[category]
        if panels:
            qualitative[category] = panels
        results["categories"][category] = entry
        results["timings_seconds"][category] = timings
    if s.real_airplanes and "airplane" in s.categories:
        real = _real_airplanes(s, out / "real_airplanes", console)
        if real is not None:
            results["real_airplanes"] = real
    results["timings_seconds"]["total"] = time.perf_counter() - started
    write_keypoint_report(results, out, qualitative)
    return results


def _panels(shapes: list, predictions: Path, count: int = 4) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``(moved cloud, predicted keypoints, ground truth)`` of the first test shapes."""
    from useek.geometry.transforms import apply_transform

    saved = np.load(predictions)
    return [
        (apply_transform(saved["transforms"][i].astype(np.float64), shapes[i].points), saved["pred"][i], saved["gt"][i])
        for i in range(min(count, len(shapes)))
    ]


def _ablations(category: str, models: CategoryModels, shapes: list, s: KeypointBenchmarkSettings, out: Path, console: Console) -> dict[str, Any]:
    """USEEK at fewer input points and at several NMS radii (same shapes and transforms)."""
    found: dict[str, Any] = {"points": {}, "nms_radius": {}}
    for n in POINT_COUNTS:
        method = ResampledMethod(build_method("useek", category, model=str(models.student)), n)
        found["points"][str(n)] = _evaluate(method, shapes, category, "test", s, True, out / f"points_{n}")
    for r in NMS_RADII:
        method = build_method("useek", category, model=str(models.student), nms_radius=r)
        found["nms_radius"][str(r)] = _evaluate(method, shapes, category, "test", s, True, out / f"nms_{r}")
    console.print(
        "  ablation, points: "
        + ", ".join(f"{n}: {100 * m['miou']:.1f}%" for n, m in found["points"].items())
        + " | NMS radius: "
        + ", ".join(f"{r}: {100 * m['miou']:.1f}%" for r, m in found["nms_radius"].items())
    )
    return found


def _training_ablations(
    category: str, source: DataSource, models: CategoryModels, shapes: list, s: KeypointBenchmarkSettings, out: Path, console: Console
) -> dict[str, Any]:
    """USEEK students trained with other negative factors, label thresholds and expansions, all
    for ``training_ablation_epochs`` epochs (the baseline too, so rows compare), from the same
    teacher and channels, evaluated on the same shapes and transforms."""
    from useek.pipeline import labels_stage

    pipe = pipeline_settings(s, category, source)
    root = Path(pipe.out) / "ablations"
    epochs = s.training_ablation_epochs
    fit = pipe.fit_config("student", epochs)
    found: dict[str, Any] = {"epochs": epochs, "variants": {}}
    for name in s.training_ablation_variants:
        negatives, threshold, expansion = TRAINING_ABLATIONS[name]
        start = time.perf_counter()
        default_labels = models.labels is not None and (threshold, expansion) == TRAINING_ABLATIONS["baseline"][1:]
        labels_dir = models.labels if default_labels else root / f"labels_t{threshold}_e{expansion}"
        labels = labels_stage(models.teacher, source.root, labels_dir, models.channels, expansion, threshold, pipe.student_points, console, s.progress)
        run_dir = root / f"student_n{negatives}_t{threshold}_e{expansion}_ep{epochs}"
        student = train_student_stage(labels, run_dir, pipe.student_loss, negatives, pipe.student_size, fit, console, f"student ({name})")
        metrics = _evaluate(build_method("useek", category, model=str(student)), shapes, category, "test", s, True, out / name.replace(" ", "_"))
        metrics.update({"negatives": negatives, "threshold": threshold, "expansion": expansion, "seconds": time.perf_counter() - start})
        found["variants"][name] = metrics
        console.print(f"  training ablation {name:15s} mIoU {100 * metrics['miou']:5.1f}%  DAS {100 * metrics['das']:5.1f}%")
    return found


def _real_airplanes(s: KeypointBenchmarkSettings, out: Path, console: Console) -> dict[str, Any] | None:
    """Models trained on procedural airplanes, tested on every real airplane the data root
    holds (a real-shape transfer check); None when it holds none."""
    if count_shapes(Path(s.data), "airplane", "all") == 0 or count_shapes(Path(s.data), "airplane", "train") >= MIN_REAL_TRAIN:
        return None
    shapes = _test_shapes(Path(s.data), "airplane", "all", None)
    console.rule("[bold]real airplanes (models trained on procedural airplanes)")
    source = DataSource(Path(s.procedural), "procedural")
    models = train_category(s, "airplane", source, console)
    found: dict[str, Any] = {"n": len(shapes), "data_root": str(s.data), "rows": {}}
    for row, factory, transform in row_methods("airplane", models, source, s.rows):
        metrics = _evaluate(factory(), shapes, "airplane", "all", s, transform, out / row)
        found["rows"][row] = metrics
        console.print(f"  {ROWS[row].label:44s} mIoU {100 * metrics['miou']:5.1f}%  DAS {100 * metrics['das']:5.1f}%")
    return found


def load_results(out: Path) -> dict[str, Any]:
    """The ``results.json`` of a finished benchmark."""
    return read_json(Path(out) / "results.json")


__all__ = [
    "KEYPOINT_ROWS",
    "NMS_RADII",
    "PAPER_MIOU",
    "POINT_COUNTS",
    "ROWS",
    "ROW_LABELS",
    "TRAINING_ABLATIONS",
    "BenchmarkRow",
    "CategoryModels",
    "DataSource",
    "KeypointBenchmarkSettings",
    "ResampledMethod",
    "load_results",
    "pipeline_settings",
    "resolve_data",
    "row_method",
    "row_methods",
    "run_keypoint_benchmark",
    "train_category",
]
