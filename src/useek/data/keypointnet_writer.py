"""Writing a data set in KeypointNet's layout (:mod:`useek.data.keypointnet` reads it back).

:func:`write_keypointnet` output read back with :func:`~useek.data.keypointnet.load_category`
(``split="all"``, ``semantic_ids=None``) gives the written shapes exactly: same ids, same float32
points and keypoints, keypoints ordered by semantic id.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from useek.data.categories import CATEGORIES
from useek.data.keypointnet import SPLITS, XYZ_TOLERANCE, annotation_path, check_id, cloud_path
from useek.data.pcd import write_pcd
from useek.data.records import KeypointShape
from useek.data.tables import checked_points
from useek.io import atomic_write_bytes

__all__ = ["write_keypointnet"]


def _shape_entry(shape: KeypointShape, n: int, root: Path) -> tuple[dict, np.ndarray]:
    """Check one shape for writing; return its JSON entry and float32 points."""
    label = f"shape {n} ({shape.class_id}-{shape.model_id})"
    for what in ("class_id", "model_id"):
        err = check_id(getattr(shape, what), what)
        if err:
            raise ValueError(f"{label}: {err}")
    points = checked_points(shape.points, cloud_path(root, shape.class_id, shape.model_id))
    sem = np.asarray(shape.semantic_ids)
    idx = np.asarray(shape.point_indices)
    xyz = np.asarray(shape.keypoints_xyz, dtype=np.float64)
    g = sem.shape[0] if sem.ndim == 1 else -1
    if g < 0 or idx.shape != (g,) or xyz.shape != (g, 3):
        raise ValueError(
            f"{label}: semantic_ids {sem.shape}, point_indices {idx.shape} and keypoints_xyz {xyz.shape} "
            "must have shapes (G,), (G,), (G, 3)"
        )
    for arr, what in ((sem, "semantic_ids"), (idx, "point_indices")):
        if g and not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"{label}: {what} must be integers, got dtype {arr.dtype}")
    if g and (idx.min() < 0 or idx.max() >= points.shape[0]):
        raise ValueError(f"{label}: point_indices must lie in [0, {points.shape[0]})")
    if not np.isfinite(xyz).all():
        raise ValueError(f"{label}: keypoints_xyz has NaN or infinite values")
    xyz32 = xyz.astype(np.float32)
    if g:
        diff = np.abs(points[idx].astype(np.float64) - xyz32).max()
        if diff > XYZ_TOLERANCE:
            raise ValueError(
                f"{label}: keypoints_xyz is {diff:.3g} away from points[point_indices] "
                f"(tolerance {XYZ_TOLERANCE}); the reader would refuse it"
            )
    entry = {
        "class_id": shape.class_id,
        "model_id": shape.model_id,
        "keypoints": [
            {
                # float64 of the float32 value: json round-trips it exactly.
                "xyz": [float(v) for v in xyz32[k].tolist()],
                "rgb": [255, 255, 255],
                "semantic_id": int(sem[k]),
                "pcd_info": {"point_index": int(idx[k])},
            }
            for k in range(g)
        ],
        "symmetries": {},
    }
    return entry, points


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``folder/.lock`` (POSIX) while splits are rewritten."""
    folder.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - non-POSIX
        yield
        return
    with open(folder / ".lock", "a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def write_keypointnet(
    root: str | os.PathLike[str],
    category: str,
    shapes: list[KeypointShape],
    splits: dict[str, list[KeypointShape]],
) -> None:
    """Write a category in KeypointNet's layout so that :func:`load_category` reads it back.

    Writes ``pcds/<class_id>/<model_id>.pcd`` (ascii, KeypointNet's layout, shortest text that
    reads back to the exact float32 values), then ``annotations/<category>.json`` (official
    format without ``mesh_info``, ``symmetries`` empty), then merges into
    ``splits/{train,val,test}.txt``: lines of other class ids are kept, this class id's lines are
    replaced by ``splits[name]`` (none when the split is absent from ``splits``), and the whole
    file is written sorted and without duplicates (so the result does not depend on the order in
    which categories are written). Every file is written atomically (temporary file +
    ``os.replace``); split files are rewritten under a lock file.

    Args:
        root: destination root (created when missing).
        category: category name (the annotation file's name).
        shapes: the shapes, all of one class id (the registry's when ``category`` is known).
        splits: ``{"train": [...], "val": [...], "test": [...]}``: shapes (or their
            ``<class_id>-<model_id>`` keys) from ``shapes``; each in at most one split.

    Raises:
        ValueError: inconsistent input (mixed or wrong class id, duplicate model ids, unknown
            split name, split member not among ``shapes``, keypoints that are not cloud points).
    """
    root = Path(root)
    name = category.strip().lower()
    if not name or check_id(name, "category"):
        raise ValueError(f"invalid category name {category!r}")
    known = CATEGORIES[name].class_id if name in CATEGORIES else None
    class_ids = {s.class_id for s in shapes}
    if len(class_ids) > 1:
        raise ValueError(f"shapes of one category must share a class id, got {sorted(class_ids)}")
    class_id = next(iter(class_ids)) if class_ids else known
    if class_id is None:
        raise ValueError(f"cannot tell the class id of unknown category {name!r} without shapes")
    if known is not None and class_id != known:
        raise ValueError(f"category {name!r} has class id {known}, the shapes have {class_id}")

    entries, clouds, keys = [], [], set()
    for n, shape in enumerate(shapes):
        if shape.key in keys:
            raise ValueError(f"shape {n}: model id {shape.model_id!r} appears twice")
        keys.add(shape.key)
        entry, points = _shape_entry(shape, n, root)
        entries.append(entry)
        clouds.append(points)

    members: dict[str, list[str]] = {}
    owner: dict[str, str] = {}
    for split_name, items in splits.items():
        if split_name not in SPLITS:
            raise ValueError(f"unknown split {split_name!r}; expected {', '.join(SPLITS)}")
        members[split_name] = []
        for item in items:
            key = item if isinstance(item, str) else item.key
            if key not in keys:
                raise ValueError(f"split {split_name!r}: {key} is not among the written shapes")
            if key in owner:
                raise ValueError(f"{key} is in both split {owner[key]!r} and {split_name!r}")
            owner[key] = split_name
            members[split_name].append(key)

    for shape, points in zip(shapes, clouds):
        write_pcd(cloud_path(root, shape.class_id, shape.model_id), points, precision=None)
    text = json.dumps(entries)
    atomic_write_bytes(annotation_path(root, name), text.encode("utf-8"))

    split_dir = root / "splits"
    with _locked(split_dir):
        for split_name in SPLITS:
            path = split_dir / f"{split_name}.txt"
            lines = []
            if path.is_file():
                lines = [ln.strip() for ln in path.read_text(encoding="utf-8-sig").splitlines()]
                lines = [ln for ln in lines if ln and ln.partition("-")[0] != class_id]
            lines.extend(members.get(split_name, []))
            body = "".join(f"{ln}\n" for ln in sorted(set(lines)))
            atomic_write_bytes(path, body.encode("utf-8"))
