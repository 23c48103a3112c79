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


def _threads(threads: int) -> None:
    import torch

    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    torch.set_num_threads(max(1, threads))


def _fail(message: str) -> None:
    console.print(f"[bold red]error:[/] {message}")
    raise typer.Exit(code=2)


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
    console.print(report.summary() if hasattr(report, "summary") else report)


@app.command()
def evaluate(
    method: str = typer.Option(..., help="Registered keypoint method (see `useek methods`)."),
    data: Path = typer.Option(..., help="KeypointNet-format data root (real or generated)."),
    category: str = typer.Option(..., help="Category name."),
    split: str = typer.Option("test", help="Split: train, val, test or all."),
    out: Path = typer.Option(..., help="Output folder for metrics.json and predictions.npz."),
    seed: int = typer.Option(0, help="Seed of the per-shape random SE(3) transforms."),
    no_transform: bool = typer.Option(False, "--no-transform", help="Evaluate on canonical (aligned) clouds."),
    model: Optional[str] = typer.Option(None, help="Model name or run folder, for learned methods."),
    keypoints: Optional[int] = typer.Option(None, "--k", help="Number of keypoints, for methods that take one."),
    limit: Optional[int] = typer.Option(None, min=1, help="Evaluate only the first N shapes."),
    threads: int = typer.Option(2, min=1, help="Torch threads."),
) -> None:
    """Evaluate a keypoint method with the SE(3) KeypointNet protocol: each shape gets a seeded
    random rotation and translation, the method sees only the moved cloud, and mIoU (threshold
    0.1 x the longest canonical span), its threshold curve and the dual alignment score are
    written to OUT/metrics.json, with predictions in OUT/predictions.npz."""
    from useek.data.keypointnet import load_category
    from useek.evaluation import build_method, evaluate_method

    _threads(threads)
    try:
        dataset = load_category(data, category, split=split)
        shapes = list(dataset.shapes)[:limit] if limit else list(dataset.shapes)
        options = {k: v for k, v in {"model": model, "k": keypoints}.items() if v is not None}
        detector = build_method(method, category, **options)
        result = evaluate_method(detector, shapes, category, split=split, seed=seed, transform=not no_transform, progress=True)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    result.save(out)
    console.print(
        f"{method} on {category}/{split} ({len(shapes)} shapes, {'canonical' if no_transform else 'SE(3)'}): "
        f"mIoU {100 * result.miou:.1f}%  DAS {100 * result.das:.1f}%  "
        f"{1000 * result.seconds_per_cloud:.1f} ms/cloud -> {out / 'metrics.json'}"
    )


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
    method: str = typer.Option("iss", help="Keypoint method."),
    seed: int = typer.Option(0, help="Seed of shapes and poses."),
    threads: int = typer.Option(2, min=1, help="Torch threads."),
) -> None:
    """The main job: generate unseen procedural shapes, move each by a random SE(3) transform,
    detect keypoints, print mIoU per category and write one PNG per category."""
    from useek.demo import run_demo_category

    _threads(threads)
    table = Table(title=f"{method}: keypoints on unseen shapes in random SE(3) poses")
    for col in ("category", "shapes", "mIoU %", "DAS %", "ms / cloud", "picture"):
        table.add_column(col)
    summary = []
    for category in [c.strip() for c in categories.split(",") if c.strip()]:
        try:
            res = run_demo_category(category, method, count, out, seed=seed)
        except ValueError as exc:
            _fail(str(exc))
        r = res.result
        table.add_row(category, str(len(r.model_ids)), f"{100 * r.miou:.1f}", f"{100 * r.das:.1f}",
                      f"{1000 * r.seconds_per_cloud:.1f}", str(res.picture))
        summary.append({**r.metrics(), "picture": str(res.picture)})
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    console.print(table)


if __name__ == "__main__":  # pragma: no cover
    app()
