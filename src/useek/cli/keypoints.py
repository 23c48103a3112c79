"""Keypoint commands: data generation, training (teacher, labels, student), evaluation, detection,
the pipeline and the demo."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from useek.cli.common import (
    RerunFile,
    DataCategory,
    EvalIds,
    Categories,
    Epochs,
    GlobalBatch,
    KeypointNetRoot,
    LabelFolder,
    LearningRate,
    MaxSteps,
    Progress,
    Resume,
    RunFolder,
    StudentEpochs,
    TeacherEpochs,
    Threads,
    ThreadsPerProcess,
    Workers,
    _csv,
    _check_outputs,
    _emit_json,
    _fail,
    _train,
    _parse_channels,
    _threads,
    app,
    console,
)
from useek.io import atomic_write_json, read_json


@app.command()
def generate(
    category: str = typer.Option(..., help="Procedural category: airplane, chair, guitar, knife or mug."),
    count: int = typer.Option(1000, min=1, help="Number of shapes to generate."),
    out: Path = typer.Option(..., help="Output data root (KeypointNet layout; other categories there are kept)."),
    seed: int = typer.Option(0, help="Seed; the same seed gives the same data set."),
    points: int = typer.Option(2048, min=16, help="Points per cloud."),
    workers: Workers = 2,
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
    category: DataCategory = ...,
    split: str = typer.Option("test", help="Split: train, val, test or all."),
    out: Path = typer.Option(..., help="Output folder for metrics.json and predictions.npz."),
    seed: int = typer.Option(0, help="Seed of the per-shape random SE(3) transforms."),
    no_transform: bool = typer.Option(False, "--no-transform", help="Evaluate on canonical (aligned) clouds."),
    model: Optional[str] = typer.Option(None, help="Model name or run folder, for learned methods."),
    keypoints: Optional[int] = typer.Option(None, "--k", help="Number of keypoints, for methods that take one."),
    channels: Optional[str] = typer.Option(None, help="Teacher channels to output, e.g. 0,2,3 (method teacher)."),
    limit: Optional[int] = typer.Option(None, min=1, help="Evaluate only the first N shapes."),
    threads: Threads = 2,
    eval_ids: EvalIds = None,
) -> None:
    """Evaluate a keypoint method with the SE(3) KeypointNet protocol: each shape gets a seeded
    random rotation and translation, the method sees only the moved cloud, and mIoU (threshold
    0.1 x the longest canonical span), its threshold curve and the dual alignment score are
    written to OUT/metrics.json, with predictions in OUT/predictions.npz."""
    from useek.data.categories import resolve_category
    from useek.data.keypointnet import load_category
    from useek.evaluation import build_method, evaluate_method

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


@app.command("train-teacher")
def train_teacher(
    data: KeypointNetRoot = ...,
    category: str = typer.Option(..., help="Category to train on (its train split; val selects the checkpoint)."),
    out: RunFolder = ...,
    keypoints: Optional[int] = typer.Option(None, "--keypoints", "-k", help="K (default: the category's, e.g. airplane 5)."),
    epochs: Epochs = 15,
    batch_size: GlobalBatch = 16,
    lr: LearningRate = 1e-3,
    points: int = typer.Option(1024, min=64, help="Points per cloud after deterministic FPS."),
    size: str = typer.Option(
        "cpu",
        help="Architecture: cpu (default, PointNet++ at about half the widths), original, or sprin "
        "(the SE(3)-invariant network as encoder: the 'w/ SPRIN encoder' baseline).",
    ),
    augment: str = typer.Option("none", help="none, or so3: a fresh random rotation per sample and step."),
    seed: int = typer.Option(0, help="Seed (weights, batch order, augmentation)."),
    resume: Resume = False,
    threads: ThreadsPerProcess = 2,
    max_steps: MaxSteps = None,
    progress: Progress = True,
) -> None:
    """Train the Skeleton Merger teacher self-supervised on canonical clouds of one category.

    Checkpoints are atomic and written every epoch; `--resume` continues after a kill, losing
    at most the epoch in progress. Runs unchanged under `torchrun --nproc_per_node N`
    (DistributedDataParallel, gloo on CPU).
    """
    from useek.data.categories import resolve_category
    from useek.training.teacher import TeacherSettings, TeacherTask, teacher_model_config

    def make_task() -> tuple[TeacherTask, str]:
        cat = resolve_category(category, data)
        k = keypoints if keypoints is not None else cat.teacher_keypoints
        model_cfg = teacher_model_config(k, size, points)
        settings = TeacherSettings(category=cat.name, num_keypoints=k, n_points=points, augment=augment, model=model_cfg)
        return TeacherTask(data, settings), f"teacher {category} K={k}"

    fit_options = dict(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, progress=progress, max_steps=max_steps)
    _train(make_task, out, resume, threads, **fit_options)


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
    labels: LabelFolder = ...,
    data: Path = typer.Option(..., help="The procedural data root (its meshes are rendered)."),
    out: Path = typer.Option(..., help="Output folder (views.npz, views.json)."),
    views: int = typer.Option(3, min=1, help="Partial views per shape."),
    kinds: str = typer.Option("ring,ring,single", help="View kinds, cycled: ring (four table-corner-like cameras about a random axis), single (one camera) or table (a ring about the up axis of one of the shape's stable rest poses: the side it rests on is missing)."),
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
    labels: LabelFolder = ...,
    views: Optional[Path] = typer.Option(None, help="Partial-view folder written by `useek label-views` (mixed with the complete clouds)."),
    out: RunFolder = ...,
    loss: str = typer.Option("bce", help="bce (masks, sampled negatives) or kl (teacher weight distributions)."),
    negatives: float = typer.Option(3.0, help="Sampled negatives per positive, per channel (bce)."),
    size: str = typer.Option("cpu", help="Network size: cpu (default), original (SPRIN-sized, for a GPU) or tiny."),
    epochs: Epochs = 30,
    batch_size: GlobalBatch = 8,
    lr: LearningRate = 1e-3,
    seed: int = typer.Option(0, help="Seed (weights, batch order, negative sampling)."),
    resume: Resume = False,
    threads: ThreadsPerProcess = 2,
    max_steps: MaxSteps = None,
    progress: Progress = True,
) -> None:
    """Train the SE(3)-invariant student on pseudo-labels (no rotation augmentation: the network
    is invariant by construction); the checkpoint is selected on the validation split."""
    from useek.training.checkpoints import CheckpointError
    from useek.training.student import StudentSettings, StudentTask

    def make_task() -> tuple[StudentTask, str]:
        settings = StudentSettings(loss=loss, negative_factor=negatives, size=size)
        return StudentTask(labels, settings, views), f"student ({loss})"

    fit_options = dict(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, progress=progress, max_steps=max_steps)
    _train(make_task, out, resume, threads, (CheckpointError,), **fit_options)


@app.command()
def detect(
    cloud: Path = typer.Argument(..., help="Point cloud file: .pcd, .ply, .npy, .xyz or .txt."),
    model: str = typer.Option(..., help="Shipped model name (see `useek models`) or student run folder."),
    out: Optional[Path] = typer.Option(None, help="Write keypoints JSON here (default: print it)."),
    png: Optional[Path] = typer.Option(None, help="Also write a picture of the keypoints on the cloud."),
    html: Optional[Path] = typer.Option(None, help="Also write an interactive 3D view (plotly)."),
    rerun: RerunFile = None,
    nms_radius: float = typer.Option(0.15, help="Suppression radius in the unit-sphere frame."),
    threads: Threads = 1,
) -> None:
    """Detect keypoints on a cloud in any pose; writes
    `{"keypoints": [[x,y,z],...], "indices": [...], "scores": [...], "model": ...}`."""
    from useek.data.cloud_io import read_cloud
    from useek.detector import Detector

    _threads(threads)
    _check_outputs(out=out, png=png, html=html, rerun=rerun)
    try:
        points = read_cloud(cloud)
        detector = Detector.load(model, nms_radius=nms_radius)
        kp = detector.detect(points)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    payload = {**kp.to_dict(), "model": str(model), "category": detector.category, "cloud": str(cloud)}
    text = json.dumps(payload, indent=2)
    _emit_json(text, out, f"{len(kp.indices)} keypoints")
    if png is not None:
        from useek.visualization import plot_keypoint_grid

        plot_keypoint_grid([points], [kp.xyz], png, titles=[f"{cloud.name} ({detector.category})"], columns=1)
    if html is not None:
        from useek.visualization import keypoints_html

        keypoints_html(points, kp.xyz, html, title=f"{cloud.name}: {detector.category} keypoints")
    if rerun is not None:
        from useek.rerun_views import log_detection

        log_detection(rerun, points, kp.xyz)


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
            m = read_json(metrics)
            extra = f"  mIoU(SE3) {100 * m.get('miou', float('nan')):.1f}% on {m.get('n_shapes', '?')} {m.get('split', '')} shapes"
        console.print(f"{name}{extra}")


@app.command()
def pipeline(
    data: Optional[Path] = typer.Option(None, help="KeypointNet-format data root (or --objects)."),
    category: Optional[str] = typer.Option(
        None, help="Category name or ShapeNet synset id: a built-in one, or any category annotated under --data (with --objects: use --name)."
    ),
    objects: Optional[Path] = typer.Option(
        None,
        help="A folder of your own objects instead of --data: meshes (.obj .ply .stl .off .glb) or clouds (.ply .pcd .npy .xyz), no annotations, "
        "consistently aligned (same up and front; else --align pca). Written as a data root to OUT/objects; evaluation is label-free.",
    ),
    name: Optional[str] = typer.Option(None, help="With --objects: the category's name."),
    align: str = typer.Option("none", help="With --objects: none (the objects are aligned) or pca (put each on its principal axes)."),
    out: Path = typer.Option(
        ..., help="Run folder: category.json, teacher/ (and teacher_seed<N>/, teacher_selection.json), channels.json, labels/, student/, eval/, summary.json."
    ),
    keypoints: Optional[int] = typer.Option(
        None, "--keypoints", "-k", help="Teacher K (default: the category's tuned one, else twice the evaluated ids, within 4..16)."
    ),
    channels: Optional[str] = typer.Option(
        None,
        help="Teacher channels the student keeps (default: the best as many as there are evaluated ids on the validation split when K is larger, else all).",
    ),
    eval_ids: EvalIds = None,
    teacher_epochs: TeacherEpochs = 15,
    teacher_seeds: int = typer.Option(
        3, min=1, help="Teacher seeds to train (seed, seed+1, ...); the one with the best kept channels on the validation split is used. "
        "A seed whose channels collapse onto one part earns another seed (at most 2 more).",
    ),
    student_epochs: StudentEpochs = 30,
    teacher_batch: int = typer.Option(16, min=1, help="Teacher batch size (at most the training shapes)."),
    student_batch: int = typer.Option(8, min=1, help="Student batch size (at most the training shapes)."),
    loss: str = typer.Option("bce", help="Student loss: bce or kl."),
    seed: int = typer.Option(0, help="Seed of every stage."),
    threads: Threads = 2,
    max_steps: MaxSteps = None,
    seed_workers: int = typer.Option(1, min=1, help="Teacher seeds trained at once, each as an independent job with --threads threads (1: one after another, in this process)."),
    executor: str = typer.Option("local", "--executor", help="Where the teacher seeds train: local (this machine's processes) or ray (pip install 'useek[ray]')."),
    ray_address: Optional[str] = typer.Option(None, "--ray-address", help="With --executor ray: the cluster's address (default: a local Ray started for the run)."),
) -> None:
    """Teacher -> pseudo-labels -> student -> SE(3) evaluation in one go; re-running resumes
    an interrupted stage and skips finished ones."""
    from useek.pipeline import PipelineSettings, run_pipeline

    _threads(threads)
    if objects is not None:
        if data is not None or category is not None:
            _fail("--objects replaces --data and --category: give --objects DIR --name NAME")
        if not name:
            _fail("--objects needs --name NAME (the category's name)")
        data, category = out / "objects", name
    elif data is None or category is None:
        _fail("give --data ROOT --category NAME, or --objects DIR --name NAME")
    settings = PipelineSettings(
        objects=objects, align=align, data=data, category=category, out=out, seed=seed, keypoints=keypoints, eval_ids=_parse_channels(eval_ids), channels=_parse_channels(channels),
        teacher_epochs=teacher_epochs, teacher_seeds=teacher_seeds, student_epochs=student_epochs, student_loss=loss, max_steps=max_steps,
        teacher_batch=teacher_batch, student_batch=student_batch, executor=executor, seed_workers=seed_workers, ray_address=ray_address,
        seed_threads=threads,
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
    categories: Categories = "airplane,chair,guitar,knife,mug",
    count: int = typer.Option(8, min=2, help="Unseen shapes per category."),
    method: str = typer.Option("auto", help="Keypoint method; auto: the shipped student where one exists, else ISS."),
    seed: int = typer.Option(0, help="Seed of shapes and poses."),
    threads: Threads = 2,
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
    atomic_write_json(out / "summary.json", result)
