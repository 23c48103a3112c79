"""``useek benchmark ...`` (the keypoint table, robustness) and ``useek ndf train / overfit / evaluate``."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from useek.cli.common import (
    CategoryJobs,
    ExecutorKind,
    RayAddress,
    Categories,
    CategoryName,
    Epochs,
    LearningRate,
    MaxSteps,
    NdfDecoder,
    NdfLatent,
    Progress,
    Resume,
    StudentEpochs,
    TeacherEpochs,
    Threads,
    _command_line,
    _csv,
    _fail,
    _train,
    _report,
    _threads,
    _widths,
    benchmark_app,
    console,
    ndf_app,
)
from useek.provenance import portable_path, provenance


@benchmark_app.command("keypoints")
def benchmark_keypoints(
    data: Path = typer.Option(..., help="KeypointNet root; a category with enough real clouds there is benchmarked on them."),
    categories: Categories = "bathtub,airplane,chair,guitar,knife",
    out: Path = typer.Option(..., help="Report folder: table.md, results.json, curves.png, qualitative.png."),
    runs: Path = typer.Option(Path("runs/benchmark"), help="Trained runs (one folder per category; reused when finished)."),
    procedural: Path = typer.Option(Path("data/procedural"), help="Procedural data root (generated when a category is absent)."),
    rows: Optional[str] = typer.Option(None, help="Comma-separated rows (default: all of the paper's table)."),
    seed: int = typer.Option(0, help="Seed of data generation, training and the SE(3) transforms."),
    teacher_epochs: TeacherEpochs = 15,
    student_epochs: StudentEpochs = 12,
    ablations: bool = typer.Option(True, help="Run USEEK's input-points and NMS-radius ablations."),
    training_ablations: Optional[str] = typer.Option(
        None, help="Categories (comma-separated) on which to train USEEK students with other negative factors, label thresholds and expansions."
    ),
    ablation_variants: Optional[str] = typer.Option(None, help="Comma-separated training-ablation variants (default: all; see TRAINING_ABLATIONS)."),
    ablation_epochs: int = typer.Option(6, min=1, help="Epochs of every training-ablation student (the baseline too)."),
    test_limit: Optional[int] = typer.Option(None, min=2, help="Evaluate only the first N test shapes (smoke runs)."),
    max_steps: Optional[int] = typer.Option(None, min=1, help="Cap on training steps per epoch (smoke runs)."),
    threads: Threads = 2,
    progress: bool = typer.Option(True, help="Show progress bars."),
    jobs: CategoryJobs = 1,
    executor: ExecutorKind = "local",
    ray_address: RayAddress = None,
) -> None:
    """Reproduce the paper's keypoint table: train what is missing (resumable), evaluate ISS,
    Skeleton Merger (plain, augmented, ICP, SPRIN encoder), USEEK w/ KL, USEEK and the teacher on
    canonical clouds with the same seeded SE(3) transforms, and write the report."""
    from useek.benchmark.keypoints import ROW_LABELS, TRAINING_ABLATIONS, KeypointBenchmarkSettings, run_keypoint_benchmark

    _threads(threads)
    _report(
        run_keypoint_benchmark,
        lambda: KeypointBenchmarkSettings(
            **_report_inputs(data, categories, out, runs, procedural, seed),
            teacher_epochs=teacher_epochs,
            student_epochs=student_epochs,
            rows=_csv(rows) or list(ROW_LABELS),
            ablations=ablations,
            training_ablations=_csv(training_ablations),
            training_ablation_variants=_csv(ablation_variants) or list(TRAINING_ABLATIONS),
            training_ablation_epochs=ablation_epochs,
            test_limit=test_limit,
            max_steps=max_steps,
            progress=progress,
        ),
        out, executor, jobs, ray_address, threads,
    )


@benchmark_app.command("robustness")
def benchmark_robustness(
    data: Path = typer.Option(..., help="KeypointNet root (real clouds where it holds enough of a category)."),
    categories: str = typer.Option("bathtub,airplane,chair,guitar,knife", help="Comma-separated categories with a shipped model."),
    out: Path = typer.Option(..., help="Report folder: table.md, results.json, one PNG per axis."),
    runs: Path = typer.Option(Path("runs/benchmark"), help="Benchmark runs (the teacher row reads the kept teacher seed of RUNS/<category>)."),
    procedural: Path = typer.Option(Path("data/procedural"), help="Procedural data root (meshes for the camera views)."),
    axes: Optional[str] = typer.Option(None, help="Comma-separated axes: noise, outliers, density, points, slab, views (default: all)."),
    test_limit: int = typer.Option(50, min=2, help="Test shapes per category."),
    seed: int = typer.Option(0, help="Seed of transforms and degradations."),
    threads: Threads = 2,
    jobs: CategoryJobs = 1,
    executor: ExecutorKind = "local",
    ray_address: RayAddress = None,
) -> None:
    """Keypoint mIoU under SE(3) with degraded input (noise, outliers, density, fewer points, a
    cut-away slab, simulated camera views) for USEEK, USEEK with outlier removal, the teacher and
    ISS."""
    from useek.benchmark.robustness import RobustnessSettings, run_robustness_benchmark

    _threads(threads)
    _report(
        run_robustness_benchmark,
        lambda: RobustnessSettings(
            **_report_inputs(data, categories, out, runs, procedural, seed),
            test_limit=test_limit,
            **({"axes": _csv(axes)} if axes else {}),
        ),
        out, executor, jobs, ray_address, threads,
    )


def _report_inputs(data: Path, categories: str, out: Path, runs: Path, procedural: Path, seed: int) -> dict:
    """The settings both benchmark reports take: data, categories, report folder, runs, seed."""
    return {"data": data, "categories": _csv(categories), "out": out, "runs": runs, "procedural": procedural, "seed": seed}


@ndf_app.command("train")
def ndf_train(
    data: Path = typer.Option(..., help="Procedural data root (meshes give the occupancy labels)."),
    category: CategoryName = ...,
    out: Path = typer.Option(..., help="Run folder (config.json, model.safetensors, last.ckpt, log.csv, occupancy.npz)."),
    epochs: Epochs = 10,
    batch_size: int = typer.Option(8, min=1, help="Clouds per batch."),
    lr: LearningRate = 1e-3,
    seed: int = typer.Option(0, help="Seed."),
    resume: Resume = False,
    threads: Threads = 2,
    max_steps: MaxSteps = None,
    progress: Progress = True,
    partial_views: int = typer.Option(0, min=0, help="Four-camera ring views per shape (cached in the run as views_V.npz), drawn in turn with the complete cloud."),
    view_kind: str = typer.Option(
        "ring", help="Those views' rings: 'ring' (about a random axis) or 'table' (about the up axis of one of the shape's stable rest poses, as an object lying on the simulator's table is seen; cached as views_table_V.npz)."
    ),
    radius: Optional[float] = typer.Option(
        None, min=0.001, help="Fixed input scale in metres: every cloud is centred and divided by it, as the original NDF (default: each cloud scaled to the unit sphere)."
    ),
    consistency: float = typer.Option(
        0.0,
        min=0.0,
        help="Weight of a view-consistency term (not in the original NDF): the drawn ring view's descriptors are pulled toward the complete cloud's at the same queries (relative L1). Needs --partial-views.",
    ),
    consistency_gap: str = typer.Option(
        "relative",
        help="The consistency term's gap: 'relative' (L1 over the complete cloud's mean |descriptor|), 'centred' (over its spread about the mean over queries, which a descriptor offset shared by every query cannot lower) or 'contrastive' (InfoNCE: each query's complete-cloud descriptor must be the view's nearest among those of queries farther than 0.1 of the cloud's radius).",
    ),
    descriptor_decay: float = typer.Option(
        0.0,
        min=0.0,
        help="Weight of a penalty on the drawn cloud's mean squared descriptor (not in the original NDF): holds the descriptors' size, which a consistency term otherwise grows.",
    ),
    init: Optional[Path] = typer.Option(None, help="Start from this NDF run's weights (same category and network; a fresh optimiser): fine-tuning."),
    latent: NdfLatent = 64,
    decoder: NdfDecoder = "256,256,256,256",
) -> None:
    """Train the NDF occupancy network (Vector-Neuron PointNet encoder) on one category; the
    occupancy labels are computed from the meshes once and cached in the run folder."""
    from useek.baselines.ndf.model import NDFConfig
    from useek.baselines.ndf.training import NDFSettings, NDFTask

    network = NDFConfig(radius=radius, latent=latent, decoder=_widths(decoder, "--decoder"))

    def make_task() -> tuple[NDFTask, str]:
        settings = NDFSettings(
            category, partial_views=partial_views, view_kind=view_kind, model=network, consistency=consistency, consistency_gap=consistency_gap,
            descriptor_decay=descriptor_decay,
        )
        return NDFTask(data, settings, cache_dir=out, init=init), f"ndf {category}"

    fit_options = dict(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, progress=progress, max_steps=max_steps)
    _train(make_task, out, resume, threads, **fit_options)


@ndf_app.command("overfit")
def ndf_overfit(
    data: Path = typer.Option(..., help="Procedural data root (meshes give the occupancy labels)."),
    category: CategoryName = ...,
    out: Path = typer.Option(..., help="JSON file: the loss, accuracy and IoU of every step."),
    labels: Optional[Path] = typer.Option(None, help="Folder caching the occupancy labels (occupancy.npz); e.g. a run folder of the same data."),
    shapes: int = typer.Option(8, min=1, help="Training shapes in the one batch."),
    steps: int = typer.Option(300, min=1, help="Adam steps on it."),
    lr: LearningRate = 1e-3,
    seed: int = typer.Option(0, help="Seed."),
    whitened: bool = typer.Option(True, "--whitened/--no-whitened", help="Feed the decoder the whitened (query, latent) dots (the default network) or not (the ablation)."),
    latent: NdfLatent = 64,
    decoder: NdfDecoder = "256,256,256,256",
    threads: Threads = 2,
) -> None:
    """Fit a fresh NDF occupancy network to one fixed batch: a capacity and optimisation check
    (the loss should approach zero) before training on the split."""
    import json

    from useek.baselines.ndf.model import NDFConfig
    from useek.baselines.ndf.training import NDFSettings, NDFTask
    from useek.training.loop import overfit_batch

    _threads(threads)
    model = NDFConfig(whitened=whitened, latent=latent, decoder=_widths(decoder, "--decoder"))
    try:
        task = NDFTask(data, NDFSettings(category, model=model), cache_dir=labels)
        history = overfit_batch(task, shapes=shapes, steps=steps, lr=lr, seed=seed)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        _fail(str(exc))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"command": _command_line(), **provenance(), "category": category, "shapes": shapes, "lr": lr, "seed": seed, "model": model.to_dict(), "history": history}, indent=1))
    last = history[-1]
    console.print(f"ndf {category}, one batch of {shapes}: loss {history[0]['loss']:.4f} -> {last['loss']:.4f}, accuracy {last['accuracy']:.3f}, IoU {last['iou']:.3f} -> {out}")


@ndf_app.command("evaluate")
def ndf_evaluate(
    run: Path = typer.Option(..., help="NDF run folder (`useek ndf train`)."),
    data: Path = typer.Option(..., help="Procedural data root (meshes give the occupancy labels)."),
    labels: Optional[Path] = typer.Option(None, help="Folder caching the occupancy labels of the current query protocol (default: the run folder); evaluate old runs on a new run's labels to compare them on the same queries."),
    split: str = typer.Option("val", help="Split: val or train."),
    out: Optional[Path] = typer.Option(None, help="JSON file for the metrics (default: print only)."),
    views: int = typer.Option(0, min=0, help="Score the encoder on this many four-camera ring views of each shape (cached beside the labels as views_N.npz, one file per count N) instead of the complete clouds."),
    view_kind: str = typer.Option("ring", help="Those views' rings: 'ring' (about a random axis) or 'table' (about a stable rest pose's up axis; views_table_N.npz)."),
    threads: Threads = 2,
) -> None:
    """Occupancy IoU, accuracy and BCE of an NDF run on every stored query of a split, beside the
    label prior, and the median latent singular values (second and third over the first); the
    encoder reads the complete clouds, or with --views the ring views, as in the simulator."""
    import json

    from useek.baselines.ndf.training import NDFSettings, NDFTask, evaluate_occupancy, load_ndf
    from useek.training.checkpoints import CheckpointError

    _threads(threads)
    if split not in ("val", "train"):
        _fail(f"--split must be val or train, got {split!r}")
    try:
        model, config = load_ndf(run)
        task = NDFTask(data, NDFSettings(config["category"], n_points=int(config["n_points"]), partial_views=views, view_kind=view_kind, model=model.config), cache_dir=labels if labels is not None else run)
        metrics = evaluate_occupancy(model, task, split, inputs="views" if views else "complete")
    except (ValueError, FileNotFoundError, CheckpointError) as exc:
        _fail(str(exc))
    report = {"command": _command_line(), **provenance(), "run": portable_path(run), "category": config["category"], "split": split, "inputs": f"{views} {view_kind} views" if views else "complete", **metrics}
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=1))
    console.print(" ".join(f"{k} {v:.4f}" if isinstance(v, float) else f"{k} {v}" for k, v in report.items() if k not in ("command", "code_version", "packages")))
