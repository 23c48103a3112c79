"""KeypointNet on disk: reading the official layout and writing data sets in the same layout.

Layout under ``root`` (the real copy lives in ``../shared/data/keypointnet``)::

    annotations/<category>.json     list of {class_id, model_id, keypoints: [{xyz, rgb, semantic_id,
                                    pcd_info: {point_index}, mesh_info: {...}}], symmetries}
    splits/{train,val,test}.txt     one "<class_id>-<model_id>" per line, all categories mixed
    pcds/<class_id>/<model_id>.pcd  2048-point clouds (x y z rgb), the annotations' frame

``mesh_info``, ``rgb`` and ``symmetries`` are optional for the reader (the writer,
:mod:`useek.data.keypointnet_writer`, omits ``mesh_info``). :func:`~useek.data.keypointnet_writer.write_keypointnet`
output read back with :func:`load_category`
(``split="all"``, ``semantic_ids=None``) gives the written shapes exactly: same ids, same float32
points and keypoints, keypoints ordered by semantic id.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from useek.data.categories import CATEGORIES, get_category
from useek.data.pcd import read_pcd
from useek.data.records import KeypointShape
from useek.io import DataFormatError, read_json, read_text

__all__ = [
    "count_shapes",
    "DROP_REASONS",
    "SPLITS",
    "KeypointDataset",
    "annotation_path",
    "cloud_path",
    "load_annotations",
    "load_category",
    "read_split",
]

SPLITS: tuple[str, ...] = ("train", "val", "test")
DROP_REASONS: tuple[str, ...] = ("not_in_split", "no_cloud", "missing_or_repeated_ids")
XYZ_TOLERANCE = 1e-4
"""Largest coordinate difference accepted between an annotated ``xyz`` and its cloud point."""

_ID_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
_EMPTY_CLOUD = np.empty((0, 3), dtype=np.float32)


def annotation_path(root: str | os.PathLike[str], category: str) -> Path:
    """``root/annotations/<category>.json``."""
    return Path(root) / "annotations" / f"{category.strip().lower()}.json"


def cloud_path(root: str | os.PathLike[str], class_id: str, model_id: str) -> Path:
    """``root/pcds/<class_id>/<model_id>.pcd``."""
    return Path(root) / "pcds" / class_id / f"{model_id}.pcd"


# ----------------------------------------------------------------------------------------------
# dataset container


@dataclass
class KeypointDataset:
    """The shapes of one category (and split) that passed the loader's filters.

    Attributes:
        category: category name.
        split: ``"train"``, ``"val"``, ``"test"`` or ``"all"``.
        shapes: the kept shapes, in annotation-file order.
        dropped: how many annotated shapes were left out, per reason (all of
            :data:`DROP_REASONS` are present): ``"not_in_split"`` (in no line of the asked split),
            ``"no_cloud"`` (cloud file missing and ``require_cloud``), ``"missing_or_repeated_ids"``
            (a requested semantic id absent or annotated more than once).
        semantic_ids: the semantic ids every shape keeps, in order (``None``: all annotated ones).
    """

    category: str
    split: str
    shapes: list[KeypointShape] = field(default_factory=list)
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    semantic_ids: tuple[int, ...] | None = None

    def __len__(self) -> int:
        return len(self.shapes)

    def __iter__(self) -> Iterator[KeypointShape]:
        return iter(self.shapes)

    def __getitem__(self, index: int | slice) -> KeypointShape | list[KeypointShape]:
        return self.shapes[index]

    def keys(self) -> list[str]:
        """``<class_id>-<model_id>`` of every shape."""
        return [s.key for s in self.shapes]

    def points_array(self) -> np.ndarray:
        """All clouds stacked as float32 (S, N, 3).

        Raises:
            ValueError: the data set is empty or the clouds differ in size.
        """
        if not self.shapes:
            raise ValueError(f"{self.category}/{self.split}: the data set is empty")
        sizes = {s.points.shape[0] for s in self.shapes}
        if len(sizes) != 1:
            raise ValueError(f"{self.category}/{self.split}: clouds differ in size ({sorted(sizes)[:5]}...)")
        return np.stack([np.asarray(s.points, dtype=np.float32) for s in self.shapes])

    def keypoints_array(self) -> np.ndarray:
        """All keypoints stacked as float32 (S, G, 3).

        Raises:
            ValueError: the data set is empty or shapes have different numbers of keypoints.
        """
        if not self.shapes:
            raise ValueError(f"{self.category}/{self.split}: the data set is empty")
        sizes = {s.keypoints_xyz.shape[0] for s in self.shapes}
        if len(sizes) != 1:
            raise ValueError(
                f"{self.category}/{self.split}: shapes have different keypoint counts {sorted(sizes)[:5]}; "
                "select fixed semantic ids"
            )
        return np.stack([np.asarray(s.keypoints_xyz, dtype=np.float32) for s in self.shapes])


# ----------------------------------------------------------------------------------------------
# reading


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_finite_number(value: object) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:  # an integer beyond the float range
        return False


_MAX_INDEX = 2**62


def check_id(value: object, what: str) -> str | None:
    """An error text when ``value`` is not a safe identifier (it becomes a path), else None."""
    if not isinstance(value, str):
        return f"{what!r} must be a string, got {type(value).__name__}"
    if not _ID_RE.match(value) or value in (".", ".."):
        return f"{what!r} {value[:60]!r} is not a valid identifier (letters, digits, '_', '-', '.')"
    return None


def _validate_entries(data: object, path: Path) -> list[dict]:
    if not isinstance(data, list):
        raise DataFormatError(f"expected a JSON list of shapes, got {type(data).__name__}", path)
    seen: dict[tuple[str, str], int] = {}
    for i, entry in enumerate(data):

        def fail(reason: str, i: int = i, entry: object = entry) -> None:
            mid = entry.get("model_id") if isinstance(entry, dict) else None
            label = f"entry {i}" + (f" (model_id {mid!r})" if isinstance(mid, str) else "")
            raise DataFormatError(f"{label}: {reason}", path)

        if not isinstance(entry, dict):
            fail(f"expected an object, got {type(entry).__name__}")
        for key in ("class_id", "model_id", "keypoints"):
            if key not in entry:
                fail(f"missing {key!r}")
        for key in ("class_id", "model_id"):
            err = check_id(entry[key], key)
            if err:
                fail(err)
        ident = (entry["class_id"], entry["model_id"])
        if ident in seen:
            fail(f"duplicate shape {ident[0]}-{ident[1]} (also entry {seen[ident]})")
        seen[ident] = i
        kps = entry["keypoints"]
        if not isinstance(kps, list):
            fail(f"'keypoints' must be a list, got {type(kps).__name__}")
        for j, kp in enumerate(kps):
            if not isinstance(kp, dict):
                fail(f"keypoint {j}: expected an object, got {type(kp).__name__}")
            for key in ("xyz", "semantic_id", "pcd_info"):
                if key not in kp:
                    fail(f"keypoint {j}: missing {key!r}")
            xyz = kp["xyz"]
            if (
                not isinstance(xyz, list)
                or len(xyz) != 3
                or not all(_is_finite_number(v) for v in xyz)
            ):
                fail(f"keypoint {j}: 'xyz' must be a list of 3 finite numbers, got {str(xyz)[:80]}")
            if not _is_int(kp["semantic_id"]) or abs(kp["semantic_id"]) >= _MAX_INDEX:
                fail(f"keypoint {j}: 'semantic_id' must be an integer, got {kp['semantic_id']!r}")
            info = kp["pcd_info"]
            if not isinstance(info, dict) or "point_index" not in info:
                fail(f"keypoint {j}: 'pcd_info' must be an object with 'point_index'")
            if not _is_int(info["point_index"]) or not 0 <= info["point_index"] < _MAX_INDEX:
                fail(
                    f"keypoint {j}: 'pcd_info.point_index' must be a non-negative integer, "
                    f"got {info['point_index']!r}"
                )
        if "symmetries" in entry and not isinstance(entry["symmetries"], (dict, list)):
            fail("'symmetries' must be an object")
    return data


def load_annotations(root: str | os.PathLike[str], category: str) -> list[dict]:
    """Read and check ``root/annotations/<category>.json``.

    Returns:
        the list of shape entries as stored (dicts), after checking their schema.

    Raises:
        FileNotFoundError: no annotation file for this category.
        DataFormatError: JSON syntax error (file, line and column), or a schema error (file and
            entry index): missing ``model_id``/``keypoints``/``xyz``/``semantic_id``/
            ``pcd_info.point_index``, wrong types, non-finite coordinates, duplicate shapes.
    """
    path = annotation_path(root, category)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no annotation file for category {category!r}")
    data = read_json(path, expect=None)  # the schema is checked below, entry by entry
    return _validate_entries(data, path)


def read_split(root: str | os.PathLike[str], split: str) -> list[str]:
    """Keys ``<class_id>-<model_id>`` listed in ``root/splits/<split>.txt``, in file order.

    Raises:
        ValueError: ``split`` is not one of ``train``, ``val``, ``test``.
        FileNotFoundError: the split file is missing.
        DataFormatError: a line is not of the form ``<class_id>-<model_id>``.
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    path = Path(root) / "splits" / f"{split}.txt"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such split file")
    keys = []
    for lineno, line in enumerate(read_text(path).splitlines(), start=1):
        key = line.strip()
        if not key or key.startswith("#"):
            continue
        class_id, sep, model_id = key.partition("-")
        if not sep or check_id(class_id, "class_id") or check_id(model_id, "model_id") or " " in key:
            raise DataFormatError(f"expected '<class_id>-<model_id>', got {key[:80]!r}", path, lineno)
        keys.append(key)
    return keys


def _resolve_ids(category: str, semantic_ids: Sequence[int] | None | str) -> tuple[int, ...] | None:
    if semantic_ids is None:
        return None
    if isinstance(semantic_ids, str):
        if semantic_ids != "eval":
            raise ValueError(f"semantic_ids must be 'eval', None or a sequence of ints, got {semantic_ids!r}")
        if category not in CATEGORIES:
            raise ValueError(
                f"no evaluation semantic ids are registered for {category!r}; "
                "pass semantic_ids explicitly (or None for all annotated keypoints)"
            )
        return tuple(get_category(category).eval_semantic_ids)
    ids = []
    for sid in semantic_ids:
        if isinstance(sid, bool) or not isinstance(sid, (int, np.integer)):
            raise ValueError(f"semantic ids must be integers, got {sid!r}")
        ids.append(int(sid))
    if len(set(ids)) != len(ids):
        raise ValueError(f"semantic ids repeat: {ids}")
    return tuple(ids)


def _check_keypoints(
    points: np.ndarray,
    indices: np.ndarray,
    xyz: np.ndarray,
    ann_path: Path,
    pcd_path: Path,
    entry: int,
    model_id: str,
) -> None:
    n = points.shape[0]
    label = f"entry {entry} (model_id {model_id!r})"
    out = np.flatnonzero(indices >= n)
    if out.size:
        j = int(out[0])
        raise DataFormatError(
            f"{label}: keypoint {j} has point_index {int(indices[j])} but {pcd_path} has {n} points", ann_path
        )
    if indices.size == 0:
        return
    diff = np.abs(points[indices].astype(np.float64) - xyz).max(axis=1)
    bad = np.flatnonzero(diff > XYZ_TOLERANCE)
    if bad.size:
        j = int(bad[0])
        raise DataFormatError(
            f"{label}: keypoint {j} xyz {xyz[j].tolist()} is {diff[j]:.3g} away from point "
            f"{int(indices[j])} {points[indices[j]].tolist()} of {pcd_path} (tolerance {XYZ_TOLERANCE})",
            ann_path,
        )


def load_category(
    root: str | os.PathLike[str],
    category: str,
    split: str = "all",
    semantic_ids: Sequence[int] | None | str = "eval",
    require_cloud: bool = True,
) -> KeypointDataset:
    """Load the annotated shapes of one category.

    Args:
        root: KeypointNet root (``annotations/``, ``splits/``, ``pcds/``).
        category: category name (``"bathtub"``); also names the annotation file.
        split: ``"train"``, ``"val"``, ``"test"`` or ``"all"`` (every annotated shape; no split
            file needed).
        semantic_ids: ``"eval"``: the registry's evaluation ids (:mod:`useek.data.categories`);
            a sequence: those ids, in that order; ``None``: every annotated keypoint, ordered by
            semantic id (stable). With ids, shapes where one is missing or repeated are dropped.
        require_cloud: drop shapes whose cloud file is missing; when ``False`` they are kept
            with an empty (0, 3) cloud and unchecked keypoints.

    Returns:
        a :class:`KeypointDataset`; ``dropped`` counts left-out shapes per reason. The reasons
        are tested in the order ``not_in_split``, ``no_cloud``, ``missing_or_repeated_ids``.

    Raises:
        ValueError: bad ``split`` or ``semantic_ids``.
        FileNotFoundError: missing annotation or split file.
        DataFormatError: malformed annotation, split or cloud file; a ``point_index`` out of the
            cloud or an ``xyz`` more than 1e-4 from ``points[point_index]``.
    """
    root = Path(root)
    name = category.strip().lower()
    ids = _resolve_ids(name, semantic_ids)
    if split != "all" and split not in SPLITS:
        raise ValueError(f"split must be 'all' or one of {', '.join(SPLITS)}, got {split!r}")
    entries = load_annotations(root, name)
    ann_path = annotation_path(root, name)
    wanted = None if split == "all" else set(read_split(root, split))

    dataset = KeypointDataset(category=name, split=split, semantic_ids=ids)
    for i, entry in enumerate(entries):
        class_id, model_id = entry["class_id"], entry["model_id"]
        if wanted is not None and f"{class_id}-{model_id}" not in wanted:
            dataset.dropped["not_in_split"] += 1
            continue
        pcd_path = cloud_path(root, class_id, model_id)
        has_cloud = pcd_path.is_file()
        if not has_cloud and require_cloud:
            dataset.dropped["no_cloud"] += 1
            continue
        kps = entry["keypoints"]
        sem = np.array([kp["semantic_id"] for kp in kps], dtype=np.int64)
        idx = np.array([kp["pcd_info"]["point_index"] for kp in kps], dtype=np.int64)
        xyz = np.array([kp["xyz"] for kp in kps], dtype=np.float64).reshape(-1, 3)
        full = KeypointShape(
            class_id=class_id,
            model_id=model_id,
            points=_EMPTY_CLOUD,
            semantic_ids=sem,
            point_indices=idx,
            keypoints_xyz=xyz.astype(np.float32),
        )
        if ids is None:
            order = np.argsort(sem, kind="stable")
            shape = KeypointShape(
                class_id, model_id, _EMPTY_CLOUD, sem[order], idx[order], full.keypoints_xyz[order]
            )
        else:
            shape = full.select(ids)
            if shape is None:
                dataset.dropped["missing_or_repeated_ids"] += 1
                continue
        if has_cloud:
            points = read_pcd(pcd_path)
            _check_keypoints(points, idx, xyz, ann_path, pcd_path, i, model_id)
            shape.points = points
        else:
            shape.points = _EMPTY_CLOUD.copy()
        dataset.shapes.append(shape)
    return dataset


def count_shapes(root: str | os.PathLike[str], category: str, split: str = "all") -> int:
    """How many usable annotated shapes of ``category`` the root holds in ``split`` (0 when it
    holds none or its files for this category are missing or malformed)."""
    try:
        return len(load_category(root, category, split=split).shapes)
    except (FileNotFoundError, DataFormatError, ValueError):
        return 0
