"""``useek benchmark robustness``: keypoint mIoU under SE(3) while the input degrades along
separate axes (noise, outliers, non-uniform density, fewer points, a cut-away slab, and partial
clouds rendered by simulated depth cameras), for USEEK with and without clean-up, the teacher
under SE(3) and ISS, on the same shapes, transforms and degradations."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from useek.executors import Executor
from useek.provenance import portable_path, provenance
from useek.checks import check_fields
from useek.data.categories import get_category
from useek.data.records import KeypointShape
from useek.evaluation.degradations import AXES
from useek.evaluation.protocol import evaluate_method
from useek.evaluation.registry import KeypointMethod, build_method
from useek.io import atomic_write_json, atomic_write_text

VIEW_LEVELS = ("single view", "4 fused views")
METHODS = ("useek", "useek + outlier removal", "useek + voxel grid", "useek + table removal", "teacher", "iss")
#: The clean-up variants: the Cleaning each applies (fractions of the cloud's diagonal).
CLEANUPS = {
    "useek + outlier removal": ("useek_clean", {"outliers": True}),
    "useek + voxel grid": ("useek_voxel", {"voxel": 0.02}),
    "useek + table removal": ("useek_table", {"plane": 0.01}),
}


@dataclass
class RobustnessSettings:
    """Everything ``useek benchmark robustness`` needs."""

    data: Path
    categories: list[str]
    out: Path
    runs: Path = Path("runs/benchmark")
    procedural: Path = Path("data/procedural")
    seed: int = 0
    test_limit: int | None = 50
    axes: list[str] = field(default_factory=lambda: [*AXES, "views"])
    progress: bool = True

    def __post_init__(self) -> None:
        check_fields(self)
        for c in self.categories:
            get_category(c)
        unknown = [a for a in self.axes if a not in AXES and a != "views"]
        if unknown:
            raise ValueError(f"unknown axes {unknown}; known: {', '.join([*AXES, 'views'])}")


@lru_cache(maxsize=64)
def _mesh_in_keypointnet_frame(root: str, class_id: str, model_id: str) -> tuple[np.ndarray, np.ndarray]:
    from useek.data.synthetic.dataset import procedural_mesh

    mesh = procedural_mesh(root, class_id, model_id)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def view_perturbation(root: Path, class_id: str, views: int) -> Callable:
    """A perturbation replacing the cloud by what ``views`` depth cameras in random directions
    see of the shape's mesh (moved by the same transform), reduced to 2048 points by FPS."""
    from useek.geometry.sampling import resample_cloud
    from useek.geometry.transforms import apply_transform
    from useek.sim.cameras import render_mesh_views, view_directions

    def perturb(moved: np.ndarray, shape: KeypointShape, T: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        vertices, faces = _mesh_in_keypointnet_frame(str(root), class_id, shape.model_id)
        cloud = render_mesh_views(vertices, faces, view_directions(views, rng), rng=rng)
        cloud = cloud[resample_cloud(cloud, 2048)] if cloud.shape[0] > 2048 else cloud
        return apply_transform(T, cloud)

    return perturb


def level_perturbation(axis: str, level: float) -> Callable:
    fn = AXES[axis][0]
    return lambda moved, shape, T, rng: fn(moved, level, rng)


def category_methods(category: str, runs: Path) -> dict[str, Callable[[], KeypointMethod]]:
    """Factories of the methods that exist for ``category``: USEEK needs a shipped model, the
    teacher a pipeline run at ``runs/<category>`` (its kept seed, see
    :func:`~useek.training.teacher_selection.chosen_teacher_run`)."""
    from useek.baselines.useek_method import DetectorMethod
    from useek.detector import Detector, shipped_models
    from useek.geometry.cleaning import Cleaning

    out: dict[str, Callable[[], KeypointMethod]] = {}
    if category not in shipped_models():
        return out
    channels = Detector.load(category).config["channels"]
    out["useek"] = lambda: DetectorMethod(Detector.load(category))
    for label, (name, options) in CLEANUPS.items():
        out[label] = lambda name=name, options=options: DetectorMethod(Detector.load(category, cleaning=Cleaning(**options)), name)
    from useek.training.teacher_selection import chosen_teacher_run

    teacher = chosen_teacher_run(Path(runs) / category)
    if (teacher / "model.safetensors").is_file():
        out["teacher"] = lambda: build_method("teacher", category, model=str(teacher), channels=channels)
    out["iss"] = lambda: build_method("iss", category, k=len(channels))
    return out


def robustness_category(s: RobustnessSettings, category: str, console: Console | None = None) -> dict[str, Any] | None:
    """One category of the benchmark, an independent job (:mod:`useek.executors`): every method
    at every level of every axis. None when the category has no shipped model."""
    from useek.benchmark.keypoints import resolve_data
    from useek.data.keypointnet import load_category

    console = console or Console()
    source = resolve_data(category, s.data, s.procedural, 1000, s.seed, s.progress)
    shapes = list(load_category(source.root, category, split="test").shapes)[: s.test_limit]
    methods = category_methods(category, s.runs)
    if not methods:
        console.print(f"[yellow]{category}: no shipped model, skipped")
        return None
    entry: dict[str, Any] = {"data": source.kind, "n_test": len(shapes), "axes": {}}
    console.rule(f"[bold]{category}[/] ({source.kind}, {len(shapes)} shapes)")
    for axis in s.axes:
        if axis == "views":
            if source.kind != "procedural":
                continue
            class_id = get_category(category).class_id
            levels = [(name, view_perturbation(source.root, class_id, 1 if i == 0 else 4)) for i, name in enumerate(VIEW_LEVELS)]
        else:
            levels = [(str(v), level_perturbation(axis, v)) for v in AXES[axis][1]]
        table: dict[str, dict[str, float]] = {}
        for method, factory in methods.items():
            detector = factory()
            table[method] = {}
            for name, perturb in levels:
                r = evaluate_method(detector, shapes, category, "test", s.seed, True, progress=False, perturb=perturb)
                table[method][name] = {"miou": r.miou, "das": r.das, "seconds_per_cloud": r.seconds_per_cloud}
            console.print(f"  {axis:9s} {method:24s} " + "  ".join(f"{n}: {100 * m['miou']:.1f}" for n, m in table[method].items()))
        entry["axes"][axis] = table
    return entry


def run_robustness_benchmark(
    s: RobustnessSettings, console: Console | None = None, command: str = "", executor: Executor | None = None, threads: int = 1,
) -> dict[str, Any]:
    """Evaluate every method at every level of every axis; write ``results.json``, ``table.md``
    and one PNG per axis into ``s.out``. Each category is one job (:func:`robustness_category`)
    on ``executor`` (default: one after another in this process), gathered in the settings' order."""
    from useek.executors import Job, values

    console = console or Console()
    started = time.perf_counter()
    results: dict[str, Any] = {
        "command": command,
        **provenance(),
        "settings": {k: portable_path(v) if isinstance(v, Path) else v for k, v in asdict(s).items()},
        "axes": {a: {"label": AXES[a][2] if a in AXES else "cameras", "levels": list(AXES[a][1]) if a in AXES else list(VIEW_LEVELS)} for a in s.axes},
        "categories": {},
    }
    here = executor is None  # in this process, the console reports
    entries = values([Job(c, robustness_category, (s, c, console) if here else (s, c), threads=threads) for c in s.categories], executor, "benchmark categories")
    results["categories"] = {c: e for c, e in entries.items() if e is not None}
    results["wall_s"] = time.perf_counter() - started
    write_robustness_report(results, Path(s.out))
    return results


def robustness_markdown(results: dict[str, Any]) -> str:
    lines = [
        "# Robustness: keypoint mIoU (%) under random SE(3) with degraded input",
        "",
        f"Command: `{results.get('command') or 'useek benchmark robustness'}`  ",
        "Same shapes, transforms and degradations for every method (seeded per shape). Ground truth is never",
        "degraded. The clean-up rows run a `useek.geometry.cleaning.Cleaning` before detection: *outlier removal*",
        "(16 neighbours, 2 standard deviations), *voxel grid* (one point per voxel of 0.02 x the diagonal) and *table",
        "removal* (the largest RANSAC plane within 0.01 x the diagonal, when it holds at least 20 % of the points).",
        "Categories marked procedural are our procedural shapes.",
        "",
    ]
    cats = list(results["categories"])
    for axis, spec in results["axes"].items():
        present = [c for c in cats if axis in results["categories"][c]["axes"]]
        if not present:
            continue
        lines += [f"## {axis} ({spec['label']})", ""]
        head = ["method", "level"] + [f"{c} ({results['categories'][c]['data']}, n={results['categories'][c]['n_test']})" for c in present]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        methods = list(results["categories"][present[0]]["axes"][axis])
        for method in methods:
            for level in [str(v) for v in spec["levels"]]:
                cells = []
                for c in present:
                    m = results["categories"][c]["axes"][axis].get(method, {}).get(level)
                    cells.append("-" if m is None else f"{100 * m['miou']:.1f}")
                lines.append(f"| {method} | {level} | " + " | ".join(cells) + " |")
        lines += ["", f"![{axis}]({axis}.png)", ""]
    lines += [f"Wall time of the whole run: {results['wall_s']:.0f} s.", ""]
    return "\n".join(lines)


def plot_axis(results: dict[str, Any], axis: str, path: Path) -> Path | None:
    from useek.visualization import pyplot

    spec = results["axes"][axis]
    cats = [c for c in results["categories"] if axis in results["categories"][c]["axes"]]
    if not cats:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, len(cats), figsize=(3.6 * len(cats), 3.2), squeeze=False)
    levels = [str(v) for v in spec["levels"]]
    for ax, c in zip(axes[0], cats):
        for method, per_level in results["categories"][c]["axes"][axis].items():
            ax.plot(range(len(levels)), [100 * per_level[lv]["miou"] for lv in levels], marker="o", label=method)
        ax.set_xticks(range(len(levels)), levels, fontsize=7)
        ax.set_title(f"{c} ({results['categories'][c]['data']})", fontsize=9)
        ax.set_xlabel(spec["label"], fontsize=8)
        ax.set_ylabel("mIoU (%)", fontsize=8)
        ax.set_ylim(0, 100)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    from useek.visualization import save_figure

    return save_figure(fig, path, dpi=100)


def write_robustness_report(results: dict[str, Any], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "results.json", results)
    atomic_write_text(out / "table.md", robustness_markdown(results))
    written = [out / "results.json", out / "table.md"]
    for axis in results["axes"]:
        p = plot_axis(results, axis, out / f"{axis}.png")
        if p is not None:
            written.append(p)
    return written


__all__ = ["METHODS", "RobustnessSettings", "category_methods", "run_robustness_benchmark", "view_perturbation", "write_robustness_report"]
