"""Shared pieces of the command line: the typer apps, the options several commands take
(declared once, as ``Annotated`` aliases; each command keeps its own default) and helpers."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console

app = typer.Typer(
    help="useek: unsupervised SE(3)-equivariant 3D keypoints for one-shot manipulation.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)
console = Console()


def package_version() -> str:
    """The installed ``useek`` distribution's version, else ``useek.__version__`` (a source tree
    on ``sys.path`` that was never installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("useek")
    except PackageNotFoundError:
        import useek

        return useek.__version__


def _print_version(value: bool) -> None:
    if value:
        console.print(f"useek {package_version()}", highlight=False)
        raise typer.Exit()


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="On a failure, show the traceback instead of one line naming the problem (exit code 2)."),
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True, help="Print the installed version and exit."),
) -> None:
    """useek: unsupervised SE(3)-equivariant 3D keypoints for one-shot manipulation."""


benchmark_app = typer.Typer(help="Long measurements that train what is missing, evaluate and write a report.", no_args_is_help=True)
app.add_typer(benchmark_app, name="benchmark")
sim_app = typer.Typer(help="One-shot pick-and-place in PyBullet (headless).", no_args_is_help=True)
app.add_typer(sim_app, name="sim")
ndf_app = typer.Typer(help="Neural Descriptor Fields baseline.", no_args_is_help=True)
app.add_typer(ndf_app, name="ndf")


# Options shared by several commands: declared once, the default stays with each command.
AllPoses = Annotated[
    bool,
    typer.Option(
        "--all-poses",
        help="Keep every drawn initial pose, also those where the ground-truth grasp cannot be executed (default: feasible episodes only).",
    ),
]
Categories = Annotated[str, typer.Option(help="Comma-separated categories.")]
CategoryName = Annotated[str, typer.Option(help="Category.")]
EvalIds = Annotated[
    Optional[str],
    typer.Option(
        help="Semantic ids to evaluate, e.g. 8,9,10,11 (default: the category's; for a category the registry does not know, "
        "the ids annotated exactly once on at least 95 % of its shapes)."
    ),
]
DataCategory = Annotated[str, typer.Option(help="Category name or ShapeNet synset id: a built-in one, or any category annotated under --data.")]
DepthNoise = Annotated[float, typer.Option(min=0.0, help="Depth-camera noise: standard deviation along each ray (m).")]
Dropout = Annotated[float, typer.Option(min=0.0, max=0.99, help="Depth-camera pixel dropout fraction.")]
Epochs = Annotated[int, typer.Option(min=1, help="Epochs.")]
GlobalBatch = Annotated[int, typer.Option(min=1, help="Global batch size (split over torchrun processes).")]
KeypointNetRoot = Annotated[Path, typer.Option(help="KeypointNet-format data root.")]
LabelFolder = Annotated[Path, typer.Option(help="Label folder written by `useek label`.")]
LearningRate = Annotated[float, typer.Option(help="Adam learning rate (on --resume, it replaces the saved run's rate).")]
NdfLatent = Annotated[int, typer.Option(min=1, help="Vector channels of the NDF latent (each a 3-vector).")]
NdfDecoder = Annotated[str, typer.Option(help="The NDF occupancy decoder's hidden widths, first to last, comma-separated.")]
MaxSteps = Annotated[Optional[int], typer.Option(min=1, help="Cap on steps per epoch (smoke tests).")]
NdfRuns = Annotated[
    Optional[Path], typer.Option(help="For --methods ...,ndf (or ndf-object, ndf-place-demo): a folder with one `useek ndf train` run per category.")
]
Perception = Annotated[
    str,
    typer.Option(
        help="What methods see: segmentation (the object's pixels of PyBullet's segmentation buffer) or scene "
        "(the whole images cut by the scene path: workspace crop, support plane, clusters; no mask)."
    ),
]
InHandCameras = Annotated[
    str, typer.Option(help="Cameras of the closed loop's looks at the held object: hand (four cameras aimed at it) or task (the table-corner cameras).")
]
ProceduralMeshes = Annotated[Path, typer.Option(help="Procedural data root with meshes.")]
Progress = Annotated[bool, typer.Option(help="Show a progress bar.")]
Resume = Annotated[bool, typer.Option("--resume", help="Continue the run in --out from its last epoch.")]
RunFolder = Annotated[Path, typer.Option(help="Run folder (config.json, model.safetensors, last.ckpt, log.csv).")]
SimSeed = Annotated[int, typer.Option(help="Seed of poses, sensor noise and planning.")]
StudentEpochs = Annotated[int, typer.Option(min=1, help="Student epochs.")]
TaskCategories = Annotated[str, typer.Option(help="Comma-separated task categories.")]
TeacherEpochs = Annotated[int, typer.Option(min=1, help="Teacher epochs.")]
Threads = Annotated[int, typer.Option(min=1, help="Torch threads.")]
ThreadsPerProcess = Annotated[int, typer.Option(min=1, help="Torch threads per process.")]
TimeLimit = Annotated[float, typer.Option(help="Seconds an episode may run before it is recorded as a timeout.")]
Workers = Annotated[int, typer.Option(min=1, help="Worker processes (with --executor ray and no --ray-address: the CPUs of the local Ray).")]
ExecutorKind = Annotated[str, typer.Option("--executor", help="Where the jobs (episodes, seeds, categories) run: local (this machine's processes) or ray (pip install 'useek[ray]').")]
RayAddress = Annotated[Optional[str], typer.Option("--ray-address", help="With --executor ray: the cluster's address (e.g. ray://head:10001, or auto); default: a local Ray started for the run.")]
CategoryJobs = Annotated[int, typer.Option("--jobs", min=1, help="Categories run at once, each an independent job with --threads threads (1: one after another, in this process).")]
RerunFile = Annotated[Optional[Path], typer.Option("--rerun", help="Also write a Rerun recording (.rrd; pip install rerun-sdk): clouds, keypoints by channel, frames, grasp poses.")]
ResumeEpisodes = Annotated[bool, typer.Option("--resume", help="Keep the episodes --out already holds for the same settings and run only the rest.")]


def _threads(threads: int) -> None:
    import torch

    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    torch.set_num_threads(max(1, threads))


def _csv(text: str | None) -> list[str]:
    """The non-empty, stripped items of a comma-separated option."""
    return [item.strip() for item in (text or "").split(",") if item.strip()]


def _command_line() -> str:
    """This invocation, as a shell command (recorded in reports; absolute paths made relative
    to the repository)."""
    import sys

    from useek.provenance import portable_command

    return "useek " + portable_command(sys.argv[1:])


def _ndf_settings(text: str | None) -> tuple[float, ...] | None:
    """``--ndf STARTS,QUERIES,ITERATIONS[,BOX_X,BOX_Y,BOX_Z]`` as a tuple, checked by
    :meth:`~useek.baselines.ndf.pose.NDFPoseSettings.from_values` (None when not given)."""
    if not text:
        return None
    from useek.baselines.ndf.pose import NDFPoseSettings

    parts = _csv(text)
    try:
        values = tuple(int(v) for v in parts[:3]) + tuple(float(v) for v in parts[3:])
    except ValueError as exc:
        raise ValueError(f"--ndf takes STARTS,QUERIES,ITERATIONS[,BOX_X,BOX_Y,BOX_Z] (integers, then metres), got {text!r}") from exc
    NDFPoseSettings.from_values(values)
    return values


def output_path_problem(path: Path) -> str | None:
    """Why a file cannot be written at ``path`` (it is a folder, or a part of its folder path is
    a file), or None."""
    if path.is_dir():
        return f"{path} is a folder, not a file"
    for parent in path.parents:
        if parent.exists():
            return None if parent.is_dir() else f"{parent} is a file, so {path} cannot be written"
    return None


def _check_outputs(**paths: Optional[Path]) -> None:
    """Refuse (one line, exit 2) before any work when an output file cannot be written; keyword
    names are the options (``html=...`` for ``--html``)."""
    for option, path in paths.items():
        problem = None if path is None else output_path_problem(Path(path))
        if problem:
            _fail(f"--{option.replace('_', '-')}: {problem}")


def _emit_json(text: str, out: Optional[Path], done: str) -> None:
    """Print a JSON document, or write it atomically to ``out`` (its folder created) and say ``done``."""
    if out is None:
        console.print_json(text)
        return
    from useek.io import atomic_write_text

    atomic_write_text(out, text + "\n")
    console.print(f"{done} -> {out}")


def _fail(message: str) -> None:
    """Print one line ``error: <message>`` (the message verbatim, brackets included) and exit with code 2."""
    from rich.markup import escape

    console.print(f"[bold red]error:[/] {escape(printable(message))}", soft_wrap=True)
    raise typer.Exit(code=2)


def printable(text: str) -> str:
    """``text`` with what a terminal cannot encode (lone surrogates from a malformed file's
    strings) written as escapes."""
    return str(text).encode("utf-8", "backslashreplace").decode("utf-8")


def _widths(text: str, option: str) -> tuple[int, ...]:
    """The positive integers of a comma-separated layer-width option (e.g. ``--decoder 256,256``)."""
    try:
        widths = tuple(int(w) for w in _csv(text))
    except ValueError:
        _fail(f"{option} must be comma-separated positive integers, got {text!r}")
    if not widths or min(widths) < 1:
        _fail(f"{option} must be comma-separated positive integers, got {text!r}")
    return widths


def _parse_channels(text: Optional[str]) -> Optional[list[int]]:
    if text is None or not text.strip():
        return None
    try:
        return [int(c) for c in text.split(",") if c.strip()]
    except ValueError:
        _fail(f"--channels must be comma-separated integers, got {text!r}")


def _train(make_task, out: Path, resume: bool, threads: int, errors: tuple = (), **fit_options) -> None:
    """Train ``make_task() -> (task, name)`` with the shared loop, ``FitConfig(**fit_options)``
    (``max_steps`` is ``max_steps_per_epoch``), and print where the selected checkpoint is.
    ``ValueError``, ``FileNotFoundError`` and ``errors`` from making the task or training end
    the command with the message."""
    from useek.training.loop import FitConfig, fit

    _threads(threads)
    fit_options["max_steps_per_epoch"] = fit_options.pop("max_steps", None)
    try:
        task, what = make_task()
    except (ValueError, FileNotFoundError, *errors) as exc:
        _fail(str(exc))
    try:
        result = fit(task, out, FitConfig(**fit_options), resume=resume)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        _fail(str(exc))
    console.print(
        f"{what}: best epoch {result.best_epoch + 1} (val loss {result.best_val_loss:.4f}), {result.seconds:.0f} s -> {out}"
    )


def _report(run, make_settings, out: Path, executor: str = "local", jobs: int = 1, ray_address: str | None = None, threads: int = 1) -> None:
    """``run(make_settings(), console, command=...)`` for a benchmark that writes OUT/table.md,
    its categories as ``jobs`` independent jobs at once on ``executor`` (1 local job: in this
    process, one category after another); bad settings or missing data end the command with the error."""
    from useek.executors import make_executor

    try:
        settings = make_settings()
        if executor == "local" and jobs == 1 and not ray_address:
            run(settings, console, command=_command_line())
        else:
            with make_executor(executor, jobs, ray_address) as pool:
                run(settings, console, command=_command_line(), executor=pool, threads=threads)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        _fail(str(exc))
    console.print(f"report -> {out / 'table.md'}")
