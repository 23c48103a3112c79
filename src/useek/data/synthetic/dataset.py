"""Write procedural data sets in KeypointNet's layout, plus the metric meshes for simulation.

Layout under ``out``::

    annotations/<category>.json, pcds/<class_id>/<model_id>.pcd, splits/{train,val,test}.txt
        (KeypointNet format, via :func:`useek.data.keypointnet_writer.write_keypointnet`)
    meshes/<class_id>/<model_id>/mesh.obj          union surface, metres, canonical frame
    meshes/<class_id>/<model_id>/parts/part_XX.obj convex parts (collision shapes), metres
    meshes/<class_id>/<model_id>/meta.json         category, seed, params, metric keypoints,
                                                   part labels, metric -> KeypointNet mapping

Shape ``i`` of a data set generated with ``seed`` uses :func:`shape_seed` ``(seed, i)``, so a
data set is reproducible and a shape can be regenerated alone with
:func:`useek.data.synthetic.generate_shape`.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from useek.data.categories import get_category
from useek.data.records import KeypointShape
from useek.data.synthetic import generate_shape
from useek.data.synthetic.base import ProceduralShape, sample_annotated_cloud
from useek.geometry.normalization import Normalization
from useek.io import atomic_write_bytes, read_json

SPLIT_NAMES = ("train", "val", "test")
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass
class GenerationReport:
    """What :func:`generate_dataset` wrote and how long it took."""

    category: str
    class_id: str
    out: Path
    count: int
    seconds: float
    workers: int
    model_ids: list[str] = field(default_factory=list)
    split_sizes: dict[str, int] = field(default_factory=dict)

    @property
    def shapes_per_second(self) -> float:
        """Throughput of the whole run."""
        return self.count / self.seconds if self.seconds > 0 else float("inf")

    def summary(self) -> str:
        """One line for the console: what was written where, split sizes and speed (the model
        ids are in the split files, not repeated here)."""
        splits = ", ".join(f"{name} {size}" for name, size in self.split_sizes.items())
        return (
            f"{self.count} {self.category} shapes ({self.class_id}) in {self.out}: "
            f"{splits}; {self.seconds:.1f} s, {self.shapes_per_second:.1f} shapes/s on {self.workers} workers"
        )


def shape_seed(seed: int, index: int, attempt: int = 0) -> int:
    """Seed of shape ``index`` in a data set generated with ``seed`` (31-bit, deterministic).

    Raises:
        ValueError: a negative seed or index.
    """
    if seed < 0 or index < 0:
        raise ValueError(f"seed and index must be non-negative, got {seed}, {index}")
    entropy = [int(seed), int(index)] + ([int(attempt)] if attempt else [])
    state = np.random.SeedSequence(entropy).generate_state(1, dtype=np.uint32)
    return int(state[0]) & 0x7FFFFFFF


def dataset_seeds(seed: int, count: int) -> list[int]:
    """Distinct shape seeds for ``count`` shapes (a rare hash collision is re-drawn)."""
    seeds: list[int] = []
    taken: set[int] = set()
    for i in range(count):
        attempt = 0
        s = shape_seed(seed, i)
        while s in taken:
            attempt += 1
            s = shape_seed(seed, i, attempt)
        taken.add(s)
        seeds.append(s)
    return seeds


def split_assignment(count: int, fractions: Sequence[float], seed: int) -> dict[str, list[int]]:
    """Shuffle ``range(count)`` with ``seed`` and cut it into train/val/test by ``fractions``.

    Raises:
        ValueError: not three non-negative fractions summing to 1.
    """
    f = np.asarray(fractions, dtype=np.float64)
    if f.shape != (3,) or np.any(f < 0) or not np.isclose(f.sum(), 1.0, atol=1e-6):
        raise ValueError(f"split_fractions must be three non-negative numbers summing to 1, got {fractions!r}")
    order = np.random.default_rng(seed).permutation(count)
    n_train = int(round(f[0] * count))
    n_val = min(int(round(f[1] * count)), count - n_train)
    cuts = {"train": order[:n_train], "val": order[n_train : n_train + n_val], "test": order[n_train + n_val :]}
    return {name: sorted(int(i) for i in idx) for name, idx in cuts.items()}


def write_obj(path: Path, mesh: trimesh.Trimesh) -> None:
    """Write ``mesh`` as a plain OBJ (vertices and triangles only, metres)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64) + 1
    text = ("v %.9g %.9g %.9g\n" * len(v)) % tuple(v.ravel().tolist())
    text += ("f %d %d %d\n" * len(f)) % tuple(f.ravel().tolist())
    atomic_write_bytes(path, text.encode())


def read_obj(path: Path) -> trimesh.Trimesh:
    """Read a plain OBJ written by :func:`write_obj` (vertex order kept, no processing)."""
    mesh = trimesh.load(path, file_type="obj", force="mesh", process=False)
    if not isinstance(mesh, trimesh.Trimesh):  # pragma: no cover - force="mesh" guarantees it
        raise ValueError(f"{path}: not a triangle mesh")
    return mesh


def mesh_dir(root: str | os.PathLike[str], class_id: str, model_id: str) -> Path:
    """Folder holding one shape's metric meshes and ``meta.json``."""
    return Path(root) / "meshes" / class_id / model_id


def shape_meta(shape: ProceduralShape, record: KeypointShape, norm: Normalization) -> dict:
    """JSON-serialisable description of a shape written next to its meshes."""
    names = get_category(shape.category).keypoint_names
    return {
        "category": shape.category,
        "class_id": record.class_id,
        "model_id": record.model_id,
        "seed": shape.seed,
        "units": "m",
        "frame": "ShapeNet canonical: y up (see useek.data.synthetic.<category> for the axes)",
        "params": shape.params,
        "keypoints": {str(k): [float(c) for c in v] for k, v in sorted(shape.keypoints.items())},
        "keypoint_names": {str(k): names.get(k, "") for k in sorted(shape.keypoints)},
        "part_labels": list(shape.part_labels),
        "parts": [f"parts/part_{i:02d}.obj" for i in range(len(shape.parts))],
        "normalization": {
            "description": "KeypointNet frame: x_kpn = (x_metric - center) / scale",
            "center": [float(c) for c in norm.center],
            "scale": float(norm.scale),
        },
    }


def write_shape_meshes(root: Path, shape: ProceduralShape, record: KeypointShape, norm: Normalization) -> Path:
    """Write ``mesh.obj``, ``parts/part_XX.obj`` and ``meta.json`` of one shape."""
    folder = mesh_dir(root, record.class_id, record.model_id)
    (folder / "parts").mkdir(parents=True, exist_ok=True)
    write_obj(folder / "mesh.obj", shape.mesh)
    for i, part in enumerate(shape.parts):
        write_obj(folder / "parts" / f"part_{i:02d}.obj", part)
    atomic_write_bytes(folder / "meta.json", json.dumps(shape_meta(shape, record, norm), indent=1).encode())
    return folder


def procedural_meta(root: str | os.PathLike[str], class_id: str, model_id: str) -> dict:
    """The ``meta.json`` of a generated shape (parts, keypoints, normalisation, parameters).

    Raises:
        FileNotFoundError: the shape was not written under ``root``.
    """
    meta_path = mesh_dir(root, class_id, model_id) / "meta.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"no procedural shape {class_id}/{model_id} under {Path(root)} ({meta_path} missing)")
    return read_json(meta_path)


def load_procedural_parts(root: str | os.PathLike[str], class_id: str, model_id: str) -> tuple[list[trimesh.Trimesh], dict]:
    """The convex parts (metres, canonical frame) and ``meta.json`` of a generated shape.

    Raises:
        FileNotFoundError: the shape was not written under ``root``.
    """
    meta = procedural_meta(root, class_id, model_id)
    folder = mesh_dir(root, class_id, model_id)
    return [read_obj(folder / rel) for rel in meta["parts"]], meta


def procedural_mesh(root: str | os.PathLike[str], class_id: str, model_id: str, frame: str = "keypointnet") -> trimesh.Trimesh:
    """The watertight union mesh (``mesh.obj``) of a generated shape, in metres
    (``frame="metric"``) or in the KeypointNet frame of its cloud and annotations
    (``"keypointnet"``: bounding-box centre 0, diagonal 1).

    Raises:
        FileNotFoundError: the shape was not written under ``root``.
        ValueError: unknown frame.
    """
    if frame not in ("keypointnet", "metric"):
        raise ValueError(f"frame must be 'keypointnet' or 'metric', got {frame!r}")
    meta = procedural_meta(root, class_id, model_id)  # the parts themselves are not needed
    mesh = read_obj(mesh_dir(root, class_id, model_id) / "mesh.obj")
    if frame == "metric":
        return mesh
    norm = meta["normalization"]
    vertices = (np.asarray(mesh.vertices) - np.asarray(norm["center"])) / float(norm["scale"])
    return trimesh.Trimesh(vertices, np.asarray(mesh.faces), process=False)


def _init_worker() -> None:
    """Pool initializer: one thread per worker process."""
    for var in THREAD_VARIABLES:
        os.environ[var] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _build_one(task: tuple[str, int, int, int, str]) -> tuple[int, KeypointShape]:
    """Generate, sample and write shape ``index``; returns its record."""
    category, index, seed, n_points, out = task
    shape = generate_shape(category, seed)
    record, norm = sample_annotated_cloud(shape, n_points=n_points, seed=seed)
    write_shape_meshes(Path(out), shape, record, norm)
    return index, record


@contextmanager
def _single_threaded_env() -> Iterator[None]:
    """Temporarily export one-thread settings so spawned workers start with them."""
    saved = {var: os.environ.get(var) for var in THREAD_VARIABLES}
    for var in THREAD_VARIABLES:
        os.environ[var] = "1"
    try:
        yield
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


def _run_tasks(tasks: list[tuple[str, int, int, int, str]], workers: int, progress: bool, label: str) -> list[KeypointShape]:
    """Run ``tasks`` serially or in a spawn-based pool, with an optional rich progress bar."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    results: dict[int, KeypointShape] = {}
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, disable=not progress, transient=False) as bar:
        job = bar.add_task(label, total=len(tasks))
        if workers <= 1:
            for task in tasks:
                index, record = _build_one(task)
                results[index] = record
                bar.advance(job)
        else:
            # spawn: workers never inherit a parent's (possibly multithreaded) native state
            ctx = mp.get_context("spawn")
            chunk = max(1, min(8, len(tasks) // (4 * workers)))
            with _single_threaded_env(), ctx.Pool(workers, initializer=_init_worker) as pool:
                for index, record in pool.imap_unordered(_build_one, tasks, chunksize=chunk):
                    results[index] = record
                    bar.advance(job)
    return [results[i] for i in range(len(tasks))]


def generate_dataset(
    category: str,
    count: int,
    out: Path,
    seed: int = 0,
    n_points: int = 2048,
    workers: int = 2,
    split_fractions: Sequence[float] = (0.7, 0.1, 0.2),
    progress: bool = True,
) -> GenerationReport:
    """Generate ``count`` shapes of ``category`` and write them under ``out``.

    Clouds, annotations and splits go through :func:`useek.data.keypointnet_writer.write_keypointnet`
    (KeypointNet format, readable by the real-data loader); each shape's metric union mesh,
    convex parts and ``meta.json`` go to ``out/meshes/<class_id>/<model_id>/``.

    Args:
        category: a procedural category (``useek.data.categories.procedural_categories()``).
        count: number of shapes (>= 1).
        out: destination root (created when missing).
        seed: data-set seed; shape seeds are :func:`shape_seed` ``(seed, index)``.
        n_points: points per cloud.
        workers: processes (1 runs in this process).
        split_fractions: train/val/test fractions (the assignment is shuffled with ``seed``).
        progress: show a rich progress bar.

    Raises:
        ValueError: unknown or non-procedural category, ``count < 1``, bad fractions.
    """
    from useek.data.keypointnet_writer import write_keypointnet
    from useek.data.synthetic import GENERATORS

    info = get_category(category)
    if info.name not in GENERATORS:
        raise ValueError(f"category {category!r} has no procedural generator; procedural: {', '.join(sorted(GENERATORS))}")
    if count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    if n_points < len(info.keypoint_names):
        raise ValueError(f"n_points must be at least {len(info.keypoint_names)}, got {n_points}")
    assignment = split_assignment(count, split_fractions, seed)
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = dataset_seeds(seed, count)
    tasks = [(info.name, i, s, int(n_points), str(out)) for i, s in enumerate(seeds)]
    records = _run_tasks(tasks, int(workers), progress, f"{info.name} x{count}")
    splits = {name: [records[i] for i in assignment[name]] for name in SPLIT_NAMES}
    write_keypointnet(out, info.name, records, splits)
    return GenerationReport(
        category=info.name,
        class_id=info.class_id,
        out=out,
        count=count,
        seconds=time.perf_counter() - start,
        workers=int(workers),
        model_ids=[r.model_id for r in records],
        split_sizes={name: len(v) for name, v in splits.items()},
    )
