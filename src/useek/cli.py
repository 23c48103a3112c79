"""The ``useek`` command line (typer). Each command is a thin layer over the library."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(
    help="useek: unsupervised SE(3)-equivariant 3D keypoints for one-shot manipulation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)
console = Console()
benchmark_app = typer.Typer(help="Long measurements that train what is missing, evaluate and write a report.", no_args_is_help=True)
app.add_typer(benchmark_app, name="benchmark")
sim_app = typer.Typer(help="One-shot pick-and-place in PyBullet (headless).", no_args_is_help=True)
app.add_typer(sim_app, name="sim")
ndf_app = typer.Typer(help="Neural Descriptor Fields baseline.", no_args_is_help=True)
app.add_typer(ndf_app, name="ndf")


def _threads(threads: int) -> None:
    import torch

    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    torch.set_num_threads(max(1, threads))


def _csv(text: str | None) -> list[str]:
    """The non-empty, stripped items of a comma-separated option."""
    return [item.strip() for item in (text or "").split(",") if item.strip()]


def _command_line() -> str:
    """This invocation, as a shell command (recorded in reports)."""
    import shlex
    import sys

    return "useek " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _ndf_settings(text: str | None) -> tuple[int, int, int] | None:
    """``--ndf STARTS,QUERIES,ITERATIONS`` as a tuple (None when not given)."""
    if not text:
        return None
    values = tuple(int(v) for v in _csv(text))
    if len(values) != 3:
        raise ValueError("--ndf takes STARTS,QUERIES,ITERATIONS")
    return values  # type: ignore[return-value]


def _fail(message: str) -> None:
    console.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(code=2)


EVAL_IDS_HELP = (
    "Semantic ids to evaluate, e.g. 8,9,10,11 (default: the category's; for a category the registry does not know, "
    "the ids annotated exactly once on at least 95 % of its shapes)."
)


@app.command()
def generate(
    category: str = typer.Option(..., help="Procedural category: airplane, chair, guitar, knife or mug."),
    count: int = typer.Option(1000, min=1, help="Number of shapes to generate."),
    out: Path = typer.Option(..., help="Output data root (KeypointNet layout; other categories there are kept)."),
    seed: int = typer.Option(0, help="Seed; the same seed gives the same data set."),
    points: int = typer.Option(2048, min=16, help="Points per cloud."),
    workers: int = typer.Option(2, min=1, help="Worker processes."),
) -> None:
    """Generate a procedural data set in KeypointNet format: annotations JSON, PCD clouds,
    train/val/test splits (70/10/20), metric meshes with their convex parts."""
    from useek.data.synthetic.dataset import generate_dataset

    try:
        report = generate_dataset(category, count, out, seed=seed, n_points=points, workers=workers)
    except ValueError as exc:
        _fail(str(exc))
    console.print(report.summary(), markup=False)


@app.command()
def evaluate(
    method: str = typer.Option(..., help="Registered keypoint method (see `useek methods`)."),
    data: Path = typer.Option(..., help="KeypointNet-format data root (real or generated)."),
    category: str = typer.Option(..., help="Category name or ShapeNet synset id (any category annotated under --data)."),
    split: str = typer.Option("test", help="Split: train, val, test or all."),
    out: Path = typer.Option(..., help="Output folder for metrics.json and predictions.npz."),
    seed: int = typer.Option(0, help="Seed of the per-shape random SE(3) transforms."),
    no_transform: bool = typer.Option(False, "--no-transform", help="Evaluate on canonical (aligned) clouds."),
    model: Optional[str] = typer.Option(None, help="Model name or run folder, for learned methods."),
    keypoints: Optional[int] = typer.Option(None, "--k", help="Number of keypoints, for methods that take one."),
    channels: Optional[str] = typer.Option(None, help="Teacher channels to output, e.g. 0,2,3 (method teacher)."),
    limit: Optional[int] = typer.Option(None, min=1, help="Evaluate only the first N shapes."),
    threads: int = typer.Option(2, min=1, help="Torch threads."),
    eval_ids: Optional[str] = typer.Option(None, help=EVAL_IDS_HELP),
) -> None:
    """Evaluate a keypoint method with the SE(3) KeypointNet protocol: each shape gets a seeded
    random rotation and translation, the method sees only the moved cloud, and mIoU (threshold
    0.1 x the longest canonical span), its threshold curve and the dual alignment score are
    written to OUT/metrics.json, with predictions in OUT/predictions.npz."""
    from useek.data.keypointnet import load_category
    from useek.evaluation import build_method, evaluate_method

    from useek.data.categories import resolve_category

    _threads(threads)
    try:
        cat = resolve_category(category, data, _parse_channels(eval_ids))
        category = cat.name
        options = {"model": model, "k": keypoints, "channels": _parse_channels(channels)}
        options = {k: v for k, v in options.items() if v is not None}
        detector = build_method(method, category, **options)
        dataset = load_category(data, category, split=split, semantic_ids=cat.eval_semantic_ids)
        shapes = list(dataset.shapes)[:limit] if limit else list(dataset.shapes)
        result = evaluate_method(detector, shapes, category, split=split, seed=seed, transform=not no_transform, progress=True)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    result.save(out)
    console.print(
        f"{method} on {category}/{split} ({len(shapes)} shapes, {'canonical' if no_transform else 'SE(3)'}): "
        f"mIoU {100 * result.miou:.1f}%  DAS {100 * result.das:.1f}%  "
        f"{1000 * result.seconds_per_cloud:.1f} ms/cloud -> {out / 'metrics.json'}"
    )


def _parse_channels(text: Optional[str]) -> Optional[list[int]]:
    if text is None or not text.strip():
        return None
    try:
        return [int(c) for c in text.split(",") if c.strip()]
    except ValueError:
        _fail(f"--channels must be comma-separated integers, got {text!r}")


def _fit_and_report(task, out: Path, cfg, resume: bool, what: str) -> None:
    """Run the shared training loop and print where the selected checkpoint is."""
    from useek.training.loop import fit

    try:
        result = fit(task, out, cfg, resume=resume)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        _fail(str(exc))
    console.print(
        f"{what}: best epoch {result.best_epoch + 1} (val loss {result.best_val_loss:.4f}), {result.seconds:.0f} s -> {out}"
    )


@app.command("train-teacher")
def train_teacher(
    data: Path = typer.Option(..., help="KeypointNet-format data root."),
    category: str = typer.Option(..., help="Category to train on (its train split; val selects the checkpoint)."),
    out: Path = typer.Option(..., help="Run folder (config.json, model.safetensors, last.ckpt, log.csv)."),
    keypoints: Optional[int] = typer.Option(None, "--keypoints", "-k", help="K (default: the category's, e.g. airplane 5)."),
    epochs: int = typer.Option(15, min=1, help="Epochs."),
    batch_size: int = typer.Option(16, min=1, help="Global batch size (split over torchrun processes)."),
    lr: float = typer.Option(1e-3, help="Adam learning rate."),
    points: int = typer.Option(1024, min=64, help="Points per cloud after deterministic FPS."),
    size: str = typer.Option(
        "cpu",
        help="Architecture: cpu (default, PointNet++ at about half the widths), original, or sprin "
        "(the SE(3)-invariant network as encoder: the 'w/ SPRIN encoder' baseline).",
    ),
    augment: str = typer.Option("none", help="none, or so3: a fresh random rotation per sample and step."),
    seed: int = typer.Option(0, help="Seed (weights, batch order, augmentation)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last epoch."),
    threads: int = typer.Option(2, min=1, help="Torch threads per process."),
    max_steps: Optional[int] = typer.Option(None, min=1, help="Cap on steps per epoch (smoke tests)."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
) -> None:
    """Train the Skeleton Merger teacher self-supervised on canonical clouds of one category.

    Checkpoints are atomic and written every epoch; `--resume` continues after a kill, losing
    at most the epoch in progress. Runs unchanged under `torchrun --nproc_per_node N`
    (DistributedDataParallel, gloo on CPU).
    """
    from useek.data.categories import resolve_category
    from useek.training.loop import FitConfig
    from useek.training.teacher import TeacherSettings, TeacherTask, teacher_model_config

    _threads(threads)
    try:
        category = resolve_category(category, data).name
        k = keypoints if keypoints is not None else resolve_category(category, data).teacher_keypoints
        model_cfg = teacher_model_config(k, size, points)
        settings = TeacherSettings(category=category, num_keypoints=k, n_points=points, augment=augment, model=model_cfg)
        task = TeacherTask(data, settings)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    cfg = FitConfig(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, progress=progress, max_steps_per_epoch=max_steps)
    _fit_and_report(task, out, cfg, resume, f"teacher {category} K={k}")


@app.command()
def label(
    teacher: Path = typer.Option(..., help="Teacher run folder."),
    data: Path = typer.Option(..., help="The data root the teacher was trained on."),
    out: Path = typer.Option(..., help="Output folder (labels.npz, labels.json)."),
    channels: Optional[str] = typer.Option(None, help="Teacher channels to keep, e.g. 1,2,3,5 (default: all)."),
    expansion: float = typer.Option(1.2, help="Scale the keypoints about the centroid by this factor."),
    threshold: float = typer.Option(0.10, help="Positive where the min-max normalised distance is below this."),
    points: int = typer.Option(2048, min=16, help="Points per student input cloud (deterministic FPS)."),
) -> None:
    """Compute pseudo-labels: K-channel per-point masks from the teacher's keypoints on every
    canonical train/val cloud, with the positive rate per channel."""
    from useek.training.labels import describe, make_labels

    try:
        labels = make_labels(teacher, data, _parse_channels(channels), expansion, threshold, n_points=points)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    labels.save(out)
    console.print(f"{describe(labels)} -> {out}")


@app.command("label-views")
def label_views(
    labels: Path = typer.Option(..., help="Label folder written by `useek label`."),
    data: Path = typer.Option(..., help="The procedural data root (its meshes are rendered)."),
    out: Path = typer.Option(..., help="Output folder (views.npz, views.json)."),
    views: int = typer.Option(3, min=1, help="Partial views per shape."),
    kinds: str = typer.Option("ring,ring,single", help="View kinds, cycled: ring (four table-corner-like cameras) or single (one camera)."),
    seed: int = typer.Option(0, help="Seed of the view directions."),
) -> None:
    """Render partial views of every labelled shape (what depth cameras see of it) and label
    them from the same teacher keypoints; `useek train-student --views OUT` trains on them too."""
    from useek.training.checkpoints import CheckpointError
    from useek.training.views import make_views

    try:
        view_set = make_views(labels, data, views, tuple(_csv(kinds)), seed)
    except (ValueError, FileNotFoundError, CheckpointError) as exc:
        _fail(str(exc))
    view_set.save(out)
    console.print(f"{len(view_set.model_ids)} shapes x {views} views -> {out}")


@app.command("train-student")
def train_student(
    labels: Path = typer.Option(..., help="Label folder written by `useek label`."),
    views: Optional[Path] = typer.Option(None, help="Partial-view folder written by `useek label-views` (mixed with the complete clouds)."),
    out: Path = typer.Option(..., help="Run folder (config.json, model.safetensors, last.ckpt, log.csv)."),
    loss: str = typer.Option("bce", help="bce (masks, sampled negatives) or kl (teacher weight distributions)."),
    negatives: float = typer.Option(3.0, help="Sampled negatives per positive, per channel (bce)."),
    size: str = typer.Option("cpu", help="Network size: cpu (default), original (SPRIN-sized, for a GPU) or tiny."),
    epochs: int = typer.Option(30, min=1, help="Epochs."),
    batch_size: int = typer.Option(8, min=1, help="Global batch size (split over torchrun processes)."),
    lr: float = typer.Option(1e-3, help="Adam learning rate."),
    seed: int = typer.Option(0, help="Seed (weights, batch order, negative sampling)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last epoch."),
    threads: int = typer.Option(2, min=1, help="Torch threads per process."),
    max_steps: Optional[int] = typer.Option(None, min=1, help="Cap on steps per epoch (smoke tests)."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
) -> None:
    """Train the SE(3)-invariant student on pseudo-labels (no rotation augmentation: the network
    is invariant by construction); the checkpoint is selected on the validation split."""
    from useek.training.checkpoints import CheckpointError
    from useek.training.loop import FitConfig
    from useek.training.student import StudentSettings, StudentTask

    _threads(threads)
    try:
        task = StudentTask(labels, StudentSettings(loss=loss, negative_factor=negatives, size=size), views)
    except (ValueError, FileNotFoundError, CheckpointError) as exc:
        _fail(str(exc))
    cfg = FitConfig(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, progress=progress, max_steps_per_epoch=max_steps)
    _fit_and_report(task, out, cfg, resume, f"student ({loss})")


@app.command()
def detect(
    cloud: Path = typer.Argument(..., help="Point cloud file: .pcd, .ply, .npy, .xyz or .txt."),
    model: str = typer.Option(..., help="Shipped model name (see `useek models`) or student run folder."),
    out: Optional[Path] = typer.Option(None, help="Write keypoints JSON here (default: print it)."),
    png: Optional[Path] = typer.Option(None, help="Also write a picture of the keypoints on the cloud."),
    html: Optional[Path] = typer.Option(None, help="Also write an interactive 3D view (plotly)."),
    nms_radius: float = typer.Option(0.15, help="Suppression radius in the unit-sphere frame."),
    threads: int = typer.Option(1, min=1, help="Torch threads."),
) -> None:
    """Detect keypoints on a cloud in any pose; writes
    `{"keypoints": [[x,y,z],...], "indices": [...], "scores": [...], "model": ...}`."""
    from useek.data.cloud_io import read_cloud
    from useek.detector import Detector

    _threads(threads)
    try:
        points = read_cloud(cloud)
        detector = Detector.load(model, nms_radius=nms_radius)
        kp = detector.detect(points)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    payload = {**kp.to_dict(), "model": str(model), "category": detector.category, "cloud": str(cloud)}
    text = json.dumps(payload, indent=2)
    if out is None:
        console.print_json(text)
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
        console.print(f"{len(kp.indices)} keypoints -> {out}")
    if png is not None:
        from useek.visualization import plot_keypoint_grid

        plot_keypoint_grid([points], [kp.xyz], png, titles=[f"{cloud.name} ({detector.category})"], columns=1)
    if html is not None:
        from useek.visualization import keypoints_html

        keypoints_html(points, kp.xyz, html, title=f"{cloud.name}: {detector.category} keypoints")


@app.command("models")
def list_models() -> None:
    """List the models shipped with the package (loadable by name, offline)."""
    from useek.detector import ZOO_DIR, shipped_models

    names = shipped_models()
    if not names:
        console.print("no shipped models")
    for name in names:
        metrics = ZOO_DIR / name / "metrics.json"
        extra = ""
        if metrics.is_file():
            m = json.loads(metrics.read_text())
            extra = f"  mIoU(SE3) {100 * m.get('miou', float('nan')):.1f}% on {m.get('n_shapes', '?')} {m.get('split', '')} shapes"
        console.print(f"{name}{extra}")


@app.command()
def pipeline(
    data: Path = typer.Option(..., help="KeypointNet-format data root."),
    category: str = typer.Option(..., help="Category name or ShapeNet synset id: a built-in one, or any category annotated under --data."),
    out: Path = typer.Option(..., help="Run folder: category.json, teacher/, labels/, student/, eval/, summary.json."),
    keypoints: Optional[int] = typer.Option(
        None, "--keypoints", "-k", help="Teacher K (default: the category's tuned one, else twice the evaluated ids, within 4..16)."
    ),
    channels: Optional[str] = typer.Option(
        None,
        help="Teacher channels the student keeps (default: the best as many as there are evaluated ids on the validation split when K is larger, else all).",
    ),
    eval_ids: Optional[str] = typer.Option(None, help=EVAL_IDS_HELP),
    teacher_epochs: int = typer.Option(15, min=1, help="Teacher epochs."),
    student_epochs: int = typer.Option(30, min=1, help="Student epochs."),
    loss: str = typer.Option("bce", help="Student loss: bce or kl."),
    seed: int = typer.Option(0, help="Seed of every stage."),
    threads: int = typer.Option(2, min=1, help="Torch threads."),
    max_steps: Optional[int] = typer.Option(None, min=1, help="Cap on steps per epoch (smoke tests)."),
) -> None:
    """Teacher -> pseudo-labels -> student -> SE(3) evaluation in one go; re-running resumes
    an interrupted stage and skips finished ones."""
    from useek.pipeline import PipelineSettings, run_pipeline

    _threads(threads)
    settings = PipelineSettings(
        data=data, category=category, out=out, seed=seed, keypoints=keypoints, eval_ids=_parse_channels(eval_ids), channels=_parse_channels(channels),
        teacher_epochs=teacher_epochs, student_epochs=student_epochs, student_loss=loss, max_steps=max_steps,
    )
    try:
        run_pipeline(settings, console)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        _fail(str(exc))
    console.print(f"summary -> {out / 'summary.json'}")


@app.command()
def methods() -> None:
    """List the registered keypoint methods."""
    from useek.evaluation import available_methods

    for name in available_methods():
        console.print(name)


@app.command()
def demo(
    out: Path = typer.Option(Path("outputs/demo"), help="Folder for the pictures and summary.json."),
    categories: str = typer.Option("airplane,chair,guitar,knife,mug", help="Comma-separated categories."),
    count: int = typer.Option(8, min=2, help="Unseen shapes per category."),
    method: str = typer.Option("auto", help="Keypoint method; auto: the shipped student where one exists, else ISS."),
    seed: int = typer.Option(0, help="Seed of shapes and poses."),
    threads: int = typer.Option(2, min=1, help="Torch threads."),
    sim_episodes: int = typer.Option(8, min=0, help="Airplane pick-and-place episodes after the keypoints (0: none)."),
) -> None:
    """The main job: generate unseen procedural shapes, move each by a random SE(3) transform,
    detect keypoints, print mIoU per category and write one PNG per category; then pick and
    place unseen airplanes in random poses with a simulated Franka Panda, one demo's grasp
    transferred through USEEK keypoint frames, and write a picture strip per episode."""
    from useek.demo import run_demo_category
    from useek.detector import shipped_models

    _threads(threads)
    table = Table(title="keypoints on unseen shapes in random SE(3) poses")
    for col in ("category", "method", "shapes", "mIoU %", "DAS %", "ms / cloud", "picture"):
        table.add_column(col)
    summary = []
    for category in _csv(categories):
        chosen = method if method != "auto" else ("useek" if category in shipped_models() else "iss")
        try:
            res = run_demo_category(category, chosen, count, out, seed=seed)
        except ValueError as exc:
            _fail(str(exc))
        r = res.result
        table.add_row(category, chosen, str(len(r.model_ids)), f"{100 * r.miou:.1f}", f"{100 * r.das:.1f}",
                      f"{1000 * r.seconds_per_cloud:.1f}", str(res.picture))
        summary.append({**r.metrics(), "picture": str(res.picture)})
    out.mkdir(parents=True, exist_ok=True)
    console.print(table)
    result: dict = {"keypoints": summary}
    if sim_episodes > 0:
        from useek.demo import run_manipulation_demo

        sim = run_manipulation_demo(out, sim_episodes, seed)
        s = sim.summary
        console.print(
            f"pick and place, {s['episodes']} unseen airplanes in random SE(3) poses (USEEK frames): "
            f"grasp {s['grasp_success']:.2f}, placed on target {s['overall_success']:.2f}, "
            f"{s['mean_wall_s']:.1f} s per episode; pictures: {', '.join(str(p) for p in sim.pictures)}"
        )
        result["pick_and_place"] = s
    (out / "summary.json").write_text(json.dumps(result, indent=2) + "\n")


@benchmark_app.command("keypoints")
def benchmark_keypoints(
    data: Path = typer.Option(..., help="KeypointNet root; a category with enough real clouds there is benchmarked on them."),
    categories: str = typer.Option("bathtub,airplane,chair,guitar,knife", help="Comma-separated categories."),
    out: Path = typer.Option(..., help="Report folder: table.md, results.json, curves.png, qualitative.png."),
    runs: Path = typer.Option(Path("runs/benchmark"), help="Trained runs (one folder per category; reused when finished)."),
    procedural: Path = typer.Option(Path("data/procedural"), help="Procedural data root (generated when a category is absent)."),
    rows: Optional[str] = typer.Option(None, help="Comma-separated rows (default: all of the paper's table)."),
    seed: int = typer.Option(0, help="Seed of data generation, training and the SE(3) transforms."),
    teacher_epochs: int = typer.Option(15, min=1, help="Teacher epochs."),
    student_epochs: int = typer.Option(12, min=1, help="Student epochs."),
    ablations: bool = typer.Option(True, help="Run USEEK's input-points and NMS-radius ablations."),
    training_ablations: Optional[str] = typer.Option(
        None, help="Categories (comma-separated) on which to train USEEK students with other negative factors, label thresholds and expansions."
    ),
    ablation_variants: Optional[str] = typer.Option(None, help="Comma-separated training-ablation variants (default: all; see TRAINING_ABLATIONS)."),
    ablation_epochs: int = typer.Option(6, min=1, help="Epochs of every training-ablation student (the baseline too)."),
    test_limit: Optional[int] = typer.Option(None, min=2, help="Evaluate only the first N test shapes (smoke runs)."),
    max_steps: Optional[int] = typer.Option(None, min=1, help="Cap on training steps per epoch (smoke runs)."),
    threads: int = typer.Option(2, min=1, help="Torch threads."),
    progress: bool = typer.Option(True, help="Show progress bars."),
) -> None:
    """Reproduce the paper's keypoint table: train what is missing (resumable), evaluate ISS,
    Skeleton Merger (plain, augmented, ICP, SPRIN encoder), USEEK w/ KL, USEEK and the teacher on
    canonical clouds with the same seeded SE(3) transforms, and write the report."""
    from useek.benchmark.keypoints import ROW_LABELS, TRAINING_ABLATIONS, KeypointBenchmarkSettings, run_keypoint_benchmark

    _threads(threads)
    try:
        settings = KeypointBenchmarkSettings(
            data=data,
            categories=_csv(categories),
            out=out,
            runs=runs,
            procedural=procedural,
            seed=seed,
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
        )
        run_keypoint_benchmark(settings, console, command=_command_line())
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    console.print(f"report -> {out / 'table.md'}")


@benchmark_app.command("robustness")
def benchmark_robustness(
    data: Path = typer.Option(..., help="KeypointNet root (real clouds where it holds enough of a category)."),
    categories: str = typer.Option("bathtub,airplane,chair,guitar,knife", help="Comma-separated categories with a shipped model."),
    out: Path = typer.Option(..., help="Report folder: table.md, results.json, one PNG per axis."),
    runs: Path = typer.Option(Path("runs/benchmark"), help="Benchmark runs (the teacher row reads RUNS/<category>/teacher)."),
    procedural: Path = typer.Option(Path("data/procedural"), help="Procedural data root (meshes for the camera views)."),
    axes: Optional[str] = typer.Option(None, help="Comma-separated axes: noise, outliers, density, points, slab, views (default: all)."),
    test_limit: int = typer.Option(50, min=2, help="Test shapes per category."),
    seed: int = typer.Option(0, help="Seed of transforms and degradations."),
    threads: int = typer.Option(2, min=1, help="Torch threads."),
) -> None:
    """Keypoint mIoU under SE(3) with degraded input (noise, outliers, density, fewer points, a
    cut-away slab, simulated camera views) for USEEK, USEEK with outlier removal, the teacher and
    ISS."""
    from useek.benchmark.robustness import RobustnessSettings, run_robustness_benchmark

    _threads(threads)
    try:
        settings = RobustnessSettings(
            data=data,
            categories=_csv(categories),
            out=out,
            runs=runs,
            procedural=procedural,
            seed=seed,
            test_limit=test_limit,
            **({"axes": _csv(axes)} if axes else {}),
        )
        run_robustness_benchmark(settings, console, command=_command_line())
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    console.print(f"report -> {out / 'table.md'}")


@ndf_app.command("train")
def ndf_train(
    data: Path = typer.Option(..., help="Procedural data root (meshes give the occupancy labels)."),
    category: str = typer.Option(..., help="Category."),
    out: Path = typer.Option(..., help="Run folder (config.json, model.safetensors, last.ckpt, log.csv, occupancy.npz)."),
    epochs: int = typer.Option(10, min=1, help="Epochs."),
    batch_size: int = typer.Option(8, min=1, help="Clouds per batch."),
    lr: float = typer.Option(1e-3, help="Adam learning rate."),
    seed: int = typer.Option(0, help="Seed."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last epoch."),
    threads: int = typer.Option(2, min=1, help="Torch threads."),
    max_steps: Optional[int] = typer.Option(None, min=1, help="Cap on steps per epoch (smoke tests)."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
    partial_views: int = typer.Option(0, min=0, help="Four-camera ring views per shape (cached in views.npz), drawn in turn with the complete cloud."),
) -> None:
    """Train the NDF occupancy network (Vector-Neuron PointNet encoder) on one category; the
    occupancy labels are computed from the meshes once and cached in the run folder."""
    from useek.baselines.ndf.training import NDFSettings, NDFTask
    from useek.training.loop import FitConfig

    _threads(threads)
    try:
        task = NDFTask(data, NDFSettings(category, partial_views=partial_views), cache_dir=out)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    cfg = FitConfig(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, progress=progress, max_steps_per_epoch=max_steps)
    _fit_and_report(task, out, cfg, resume, f"ndf {category}")


@sim_app.command("evaluate")
def sim_evaluate(
    category: str = typer.Option("airplane", help="Task category (see useek.sim.tasks)."),
    method: str = typer.Option(
        "useek",
        help="useek (shipped student, task-frame rule), useek-fit (its keypoints fitted rigidly to the demo's), oracle (ground-truth keypoints), icp, or ndf (needs --model NDF_RUN).",
    ),
    episodes: int = typer.Option(100, min=1, help="Episodes (test instances, cycled)."),
    out: Path = typer.Option(..., help="Folder for episodes.jsonl and summary.json."),
    data: Path = typer.Option(Path("data/procedural"), help="Procedural data root with meshes (generated when the category is absent)."),
    seed: int = typer.Option(0, help="Seed of poses, sensor noise and planning."),
    workers: int = typer.Option(2, min=1, help="Worker processes."),
    model: Optional[str] = typer.Option(None, help="--method useek: student name or run folder (default: the shipped one); --method ndf: the NDF run folder."),
    time_limit: float = typer.Option(60.0, help="Seconds an episode may run before it is recorded as a timeout."),
    depth_noise: float = typer.Option(0.0, min=0.0, help="Depth-camera noise: standard deviation along each ray (m)."),
    dropout: float = typer.Option(0.0, min=0.0, max=0.99, help="Depth-camera pixel dropout fraction."),
    ndf: Optional[str] = typer.Option(None, help="NDF optimisation as STARTS,QUERIES,ITERATIONS (default 4,200,150; the paper's 10,500,500)."),
    record: int = typer.Option(0, min=0, help="Record the first N episodes as OUT/episode_XXXX.gif (or .png strips, see --record-as)."),
    scanned: Optional[Path] = typer.Option(
        None, help="Mug task: run on the real scanned mug and cups in this folder (e.g. ../shared/data/scanned_objects) instead of procedural instances."
    ),
    scanned_scale: float = typer.Option(1.0, min=0.1, max=2.0, help="Uniform scale of the scanned objects (the Panda's fingers open 8 cm)."),
    record_as: str = typer.Option("gif", help="gif (an animation) or png (a strip of the key moments)."),
    all_poses: bool = typer.Option(
        False, "--all-poses", help="Keep every drawn initial pose, also those where the ground-truth grasp cannot be executed (default: feasible episodes only)."
    ),
) -> None:
    """Run pick-and-place episodes: one scripted demo per grasp, unseen instances in random SE(3)
    poses observed by four depth cameras, grasps transferred by the method, planned (OMPL) and
    executed by a Franka Panda; writes per-episode results and the success summary. Poses are
    drawn until the ground-truth grasp is executable there, unless --all-poses."""
    from dataclasses import replace

    from useek.data.keypointnet import count_shapes
    from useek.sim.cameras import CameraSettings
    from useek.sim.runner import plan_episodes, run_episodes
    from useek.sim.tasks import task_spec

    from useek.sim.methods import METHODS

    try:
        task_spec(category)
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
        if method == "ndf" and model is None:
            raise ValueError("--method ndf needs --model NDF_RUN (train one with `useek ndf train`)")
        if count_shapes(data, category, "test") == 0:
            from useek.data.synthetic.dataset import generate_dataset

            generate_dataset(category, 1000, data, seed=0)
        ndf_settings = _ndf_settings(ndf)
        camera = CameraSettings(depth_noise=depth_noise, dropout=dropout)
        if record_as not in ("gif", "png"):
            raise ValueError(f"--record-as must be gif or png, got {record_as!r}")
        configs = plan_episodes(
            category, method, data, episodes, seed, model, camera=camera, ndf_settings=ndf_settings, scanned_root=scanned, scanned_scale=scanned_scale
        )
        configs = [replace(c, record=str(out / f"episode_{c.episode:04d}.{record_as}")) if c.episode < record else c for c in configs]
        configs = [replace(c, all_poses=all_poses) for c in configs]
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    summary = run_episodes(configs, out, workers=workers, time_limit=time_limit)
    console.print_json(json.dumps(summary))


@sim_app.command("perception")
def sim_perception(
    out: Path = typer.Option(..., help="Report folder: table.md, results.json, rows.jsonl."),
    categories: str = typer.Option("airplane,guitar,knife,mug", help="Comma-separated task categories."),
    methods: str = typer.Option("useek,icp", help="Comma-separated methods compared with the oracle."),
    instances: int = typer.Option(50, min=1, help="Test instances per category."),
    data: Path = typer.Option(Path("data/procedural"), help="Procedural data root with meshes."),
    seed: int = typer.Option(0, help="Seed of the poses and the sensor noise."),
    useek_model: Optional[str] = typer.Option(
        None, help="Student run folder for --methods useek and useek-fit, with {category} standing for the category (default: the shipped students)."
    ),
    ndf_runs: Optional[Path] = typer.Option(None, help="For --methods ...,ndf: a folder with one `useek ndf train` run per category."),
    depth_noise: float = typer.Option(0.0, min=0.0, help="Depth-camera noise: standard deviation along each ray (m)."),
    dropout: float = typer.Option(0.0, min=0.0, max=0.99, help="Depth-camera pixel dropout fraction."),
    threads: int = typer.Option(1, min=1, help="Torch threads."),
) -> None:
    """Grasp transfer without physics: each method's pick pose against the oracle's, on the
    cameras' partial clouds and on complete clouds of the same objects."""
    from useek.sim.cameras import CameraSettings
    from useek.sim.perception import PerceptionSettings, run_perception_study
    from useek.sim.tasks import task_spec

    _threads(threads)
    cats, chosen = _csv(categories), _csv(methods)
    models: dict[str, dict[str, str]] = {c: {} for c in cats}
    try:
        for c in cats:
            task_spec(c)
            if useek_model:
                models[c]["useek"] = models[c]["useek-fit"] = useek_model.replace("{category}", c)
            if "ndf" in chosen:
                if ndf_runs is None:
                    raise ValueError("--methods ndf needs --ndf-runs DIR")
                models[c]["ndf"] = str(ndf_runs / c)
        settings = PerceptionSettings(instances, seed, CameraSettings(depth_noise=depth_noise, dropout=dropout))
        results = run_perception_study(cats, chosen, data, out, settings, models, _command_line())
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    from useek.sim.perception import perception_table

    typer.echo(perception_table(results))


@sim_app.command("benchmark")
def sim_benchmark(
    out: Path = typer.Option(..., help="Report folder: table.md, results.json, per-run episode files."),
    categories: str = typer.Option("airplane", help="Comma-separated task categories."),
    methods: str = typer.Option("oracle,useek,icp", help="Comma-separated methods."),
    episodes: int = typer.Option(100, min=1, help="Episodes per category and method."),
    data: Path = typer.Option(Path("data/procedural"), help="Procedural data root with meshes."),
    seed: int = typer.Option(0, help="Seed of poses, sensor noise and planning."),
    workers: int = typer.Option(2, min=1, help="Worker processes."),
    time_limit: float = typer.Option(60.0, help="Seconds an episode may run before it is recorded as a timeout."),
    depth_noise: float = typer.Option(0.0, min=0.0, help="Depth-camera noise: standard deviation along each ray (m)."),
    dropout: float = typer.Option(0.0, min=0.0, max=0.99, help="Depth-camera pixel dropout fraction."),
    ndf_runs: Optional[Path] = typer.Option(None, help="For --methods ...,ndf: a folder with one `useek ndf train` run per category."),
    ndf: Optional[str] = typer.Option(None, help="NDF optimisation as STARTS,QUERIES,ITERATIONS (default 4,200,150)."),
    all_poses: bool = typer.Option(
        False, "--all-poses", help="Keep every drawn initial pose, also those where the ground-truth grasp cannot be executed (default: feasible episodes only)."
    ),
) -> None:
    """The paper's manipulation table: every method on the same episodes, success rates with the
    paper's numbers beside ours. Episodes are feasible (the ground-truth grasp is executable)
    unless --all-poses."""
    from useek.sim.benchmark import run_manipulation_benchmark
    from useek.sim.cameras import CameraSettings
    from useek.sim.methods import METHODS
    from useek.sim.tasks import task_spec

    cats = _csv(categories)
    chosen = _csv(methods)
    try:
        for c in cats:
            task_spec(c)
        unknown = [m for m in chosen if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown methods {unknown}; known: {', '.join(METHODS)}")
        run_manipulation_benchmark(
            cats, chosen, data, out, episodes, seed, workers, time_limit, command=_command_line(),
            camera=CameraSettings(depth_noise=depth_noise, dropout=dropout),
            ndf_runs=ndf_runs,
            ndf_settings=_ndf_settings(ndf),
            all_poses=all_poses,
        )
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    console.print((out / "table.md").read_text())


if __name__ == "__main__":  # pragma: no cover
    app()
