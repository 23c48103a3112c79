"""A folder of a user's own objects (meshes or clouds, no annotations) as a category.

``useek pipeline --objects DIR --name NAME --out RUN`` turns every readable object of ``DIR`` into
a cloud, writes them as a KeypointNet-format root under ``RUN/objects/`` (no keypoints), and the
unsupervised pipeline runs on it unchanged:

* meshes (``.obj .stl .off .glb``, and ``.ply`` files with faces) are read by trimesh and
  ``n_points`` are drawn on the surface (area-weighted, seeded), as KeypointNet's clouds and the
  procedural ones are; clouds (``.pcd .npy .xyz``, ``.ply`` without faces) are read by
  :func:`useek.data.cloud_io.read_cloud` and brought to ``n_points`` by deterministic FPS (as
  the detector does with a larger input cloud);
* each cloud is centred and scaled to a bounding-box diagonal of 1, KeypointNet's normalisation;
  the scale and centre are kept in ``RUN/objects/objects.json``, so keypoints map back to the
  user's units;
* **the one assumption**: the objects are consistently aligned (the same up and front), as
  ShapeNet's are, because the teacher learns on canonical clouds. ``align="pca"`` rotates each
  object onto its principal axes instead (largest spread along x, then y, each axis signed so
  that the cloud's third moment along it is positive). It costs the semantics of the axes: a
  shape whose spreads are close, or that is symmetric along an axis, can come out turned or
  mirrored relative to the others, and the teacher then averages parts that do not correspond;
* the splits (70 / 10 / 20 % train / val / test by default) are drawn with a seed from the sorted
  file names and written to the root's ``splits/`` and to ``objects.json``.

An unreadable file stops the run with an error naming it and why (so that nothing is silently
left out), unless ``skip_unreadable``: then it is left out and listed in ``objects.json``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MESH_EXTENSIONS = (".obj", ".stl", ".off", ".glb")
CLOUD_EXTENSIONS = (".pcd", ".npy", ".xyz")
OBJECT_EXTENSIONS = (*MESH_EXTENSIONS, ".ply", *CLOUD_EXTENSIONS)
ALIGNMENTS = ("none", "pca")
OBJECTS_META = "objects.json"
MIN_POINTS = 64


class ObjectsFolderError(ValueError):
    """A folder of objects cannot be used (empty, unreadable file, too few shapes)."""


def category_class_id(name: str) -> str:
    """A stable 8-digit pseudo synset id for a user category (prefix 9, unused by ShapeNet)."""
    return "9" + f"{int(hashlib.sha1(name.encode()).hexdigest()[:12], 16) % 10**7:07d}"


def _mesh_samples(path: Path, n_points: int, seed: int):
    import trimesh

    try:
        loaded = trimesh.load(path, force="mesh", process=False)  # processing would drop non-finite vertices silently
    except Exception as exc:  # trimesh raises many types on malformed files
        raise ObjectsFolderError(f"{path}: not a readable mesh ({type(exc).__name__}: {exc})") from None
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))))
    if not np.isfinite(vertices).all():
        raise ObjectsFolderError(f"{path}: the mesh has non-finite vertices (NaN or infinite)")
    if len(faces) == 0 or float(loaded.area) <= 0.0:
        return None
    points, _ = trimesh.sample.sample_surface(loaded, n_points, seed=seed)
    return np.asarray(points, dtype=np.float64)


def read_object(path: str | Path, n_points: int = 2048, seed: int = 0) -> np.ndarray:
    """One object file as a cloud of ``n_points`` (float64, the file's units and frame).

    Raises:
        ObjectsFolderError: an unsupported extension, an unreadable file, non-finite values or
            fewer than 64 points (each naming the file).
    """
    from useek.data.cloud_io import read_cloud
    from useek.geometry.sampling import resample_cloud

    path = Path(path)
    ext = path.suffix.lower()
    if ext not in OBJECT_EXTENSIONS:
        raise ObjectsFolderError(f"{path}: unsupported extension {ext!r}; supported: {' '.join(OBJECT_EXTENSIONS)}")
    points = _mesh_samples(path, n_points, seed) if ext in (*MESH_EXTENSIONS, ".ply") else None
    if points is None:
        if ext in MESH_EXTENSIONS:
            raise ObjectsFolderError(f"{path}: the mesh has no faces with area to sample")
        try:
            points = np.asarray(read_cloud(path), dtype=np.float64)
        except (ValueError, OSError) as exc:
            raise ObjectsFolderError(f"{path}: not a readable cloud ({exc})") from None
    if not np.isfinite(points).all():
        raise ObjectsFolderError(f"{path}: non-finite coordinates")
    if len(points) < MIN_POINTS:
        raise ObjectsFolderError(f"{path}: {len(points)} points, fewer than {MIN_POINTS}")
    spread = float(np.ptp(points, axis=0).max())
    if not spread > 1e-9 * max(1.0, float(np.abs(points).max())):
        raise ObjectsFolderError(f"{path}: all its points coincide (the object has no size)")
    try:
        return points[resample_cloud(points, n_points)]
    except ValueError as exc:
        raise ObjectsFolderError(f"{path}: {exc}") from None


def pca_alignment(points: np.ndarray) -> np.ndarray:
    """Rotation R (3x3, det +1) putting ``points`` (centred) on its principal axes: ``points @
    R.T`` spreads most along x, then y; x and y are signed by a positive third moment, z
    completes a right-handed frame."""
    P = np.asarray(points, dtype=np.float64)
    P = P - P.mean(axis=0)
    _, vecs = np.linalg.eigh(P.T @ P)
    axes = vecs[:, ::-1].T.copy()  # rows: principal directions, largest first
    for i in range(2):
        if np.mean((P @ axes[i]) ** 3) < 0:
            axes[i] = -axes[i]
    axes[2] = np.cross(axes[0], axes[1])
    return axes


@dataclass
class ObjectsRoot:
    """What :func:`build_objects_root` wrote."""

    root: Path
    name: str
    class_id: str
    objects: dict[str, dict] = field(default_factory=dict)  # model id -> source file, centre, scale, rotation
    splits: dict[str, list[str]] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)  # file -> why


def build_objects_root(
    folder: str | Path,
    name: str,
    out: str | Path,
    n_points: int = 2048,
    align: str = "none",
    seed: int = 0,
    split_fractions: tuple[float, float, float] = (0.7, 0.1, 0.2),
    skip_unreadable: bool = False,
    keypoints: int | None = None,
    progress: bool = True,
) -> ObjectsRoot:
    """Write the objects of ``folder`` as a KeypointNet-format root at ``out`` (see the module
    docstring); registers the category ``name`` (no evaluated ids, teacher K ``keypoints`` or
    :data:`~useek.data.categories.LABEL_FREE_KEYPOINTS`) in this process.

    Raises:
        ObjectsFolderError: no object files, an unreadable one (unless ``skip_unreadable``), or
            fewer shapes than the splits need (one validation shape, one test shape and a
            training batch).
        ValueError: a bad ``name``, ``align`` or fractions.
    """
    from useek.data.categories import LABEL_FREE_KEYPOINTS, Category, register_category
    from useek.data.keypointnet_writer import write_keypointnet
    from useek.data.records import KeypointShape
    from useek.geometry.normalization import normalize_bounding_box

    folder, out = Path(folder), Path(out)
    if align not in ALIGNMENTS:
        raise ValueError(f"align must be one of {ALIGNMENTS}, got {align!r}")
    if len(split_fractions) != 3 or min(split_fractions) < 0 or not np.isclose(sum(split_fractions), 1.0):
        raise ValueError(f"split fractions must be three non-negative numbers summing to 1, got {split_fractions}")
    if not folder.is_dir():
        raise ObjectsFolderError(f"{folder}: not a folder")
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in OBJECT_EXTENSIONS)
    if not files:
        raise ObjectsFolderError(f"{folder}: no object files ({' '.join(OBJECT_EXTENSIONS)})")
    class_id = category_class_id(name)
    result = ObjectsRoot(out, name, class_id)
    shapes = []
    iterator = files
    if progress:
        from rich.progress import track

        iterator = track(files, description=f"reading {len(files)} objects", transient=True)
    empty = np.zeros(0, dtype=np.int64)
    for i, path in enumerate(iterator):
        try:
            points = read_object(path, n_points, seed=seed + i)
        except ObjectsFolderError as exc:
            if not skip_unreadable:
                raise
            result.skipped[str(path.relative_to(folder))] = str(exc)
            continue
        try:
            R = pca_alignment(points) if align == "pca" else np.eye(3)
            normed, norm = normalize_bounding_box((points - points.mean(axis=0)) @ R.T)
        except ValueError as exc:
            raise ObjectsFolderError(f"{path}: {exc}") from None
        model_id = f"obj{len(shapes):05d}"
        shapes.append(KeypointShape(class_id, model_id, normed.astype(np.float32), empty, empty, np.zeros((0, 3), np.float32)))
        result.objects[model_id] = {
            "file": str(path.relative_to(folder)),
            "centre": (points.mean(axis=0) + R.T @ norm.center).tolist(),
            "scale": float(norm.scale),
            "rotation": R.tolist(),
        }
    n = len(shapes)
    n_val, n_test = max(1, round(split_fractions[1] * n)), max(1, round(split_fractions[2] * n))
    if n - n_val - n_test < 2:
        raise ObjectsFolderError(f"{folder}: {n} readable objects; the splits need at least 4 (2 train, 1 validation, 1 test)")
    order = np.random.default_rng(seed).permutation(n)
    parts = {"val": order[:n_val], "test": order[n_val : n_val + n_test], "train": order[n_val + n_test :]}
    result.splits = {k: sorted(shapes[j].model_id for j in v) for k, v in parts.items()}
    register_category(Category(name, class_id, (), teacher_keypoints=keypoints or LABEL_FREE_KEYPOINTS))
    write_keypointnet(out, name, shapes, {k: [shapes[j] for j in v] for k, v in parts.items()})
    meta = {
        "name": name, "class_id": class_id, "source": str(folder), "fingerprint": folder_fingerprint(folder), "align": align, "n_points": n_points, "seed": seed,
        "keypoints": keypoints,
        "objects": result.objects, "splits": result.splits, "skipped": result.skipped,
        "frame": "model_id cloud = ((source points - centre) @ rotation.T) / scale",
    }
    from useek.io import atomic_write_json

    atomic_write_json(out / OBJECTS_META, meta)
    return result


def folder_fingerprint(folder: str | Path) -> str:
    """A content fingerprint of the object files of ``folder``: their relative names, sizes and
    SHA-256 hashes, in name order (a file added, removed, renamed or changed changes it)."""
    folder = Path(folder)
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in OBJECT_EXTENSIONS):
        digest.update(f"{path.relative_to(folder).as_posix()}\0{path.stat().st_size}\0{hashlib.sha256(path.read_bytes()).hexdigest()}\n".encode())
    return digest.hexdigest()


def objects_root_is_current(root: str | Path, folder: str | Path, n_points: int, align: str, seed: int, keypoints: int | None = None) -> bool:
    """Whether ``root`` holds the objects root :func:`build_objects_root` would write from
    ``folder`` with these settings: the same content fingerprint (not the same folder path) and
    settings."""
    path = Path(root) / OBJECTS_META
    if not path.is_file():
        return False
    try:
        meta = read_objects_meta(root)
    except ObjectsFolderError:
        return False
    wanted = {"fingerprint": folder_fingerprint(folder), "align": align, "n_points": n_points, "seed": seed, "keypoints": keypoints}
    return all(meta.get(k) == v for k, v in wanted.items())


def object_to_source(meta: dict, model_id: str, points: np.ndarray) -> np.ndarray:
    """Points of the normalised cloud ``model_id`` mapped back to the source file's frame."""
    o = meta["objects"][model_id]
    return (np.asarray(points, dtype=np.float64) * o["scale"]) @ np.asarray(o["rotation"]) + np.asarray(o["centre"])


def read_objects_meta(root: str | Path) -> dict:
    """``root/objects.json`` of :func:`build_objects_root`."""
    path = Path(root) / OBJECTS_META
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ObjectsFolderError(f"{path}: not an objects description ({exc})") from None


__all__ = [
    "ALIGNMENTS", "OBJECT_EXTENSIONS", "OBJECTS_META", "ObjectsFolderError", "ObjectsRoot", "build_objects_root", "category_class_id",
    "folder_fingerprint", "object_to_source", "objects_root_is_current", "pca_alignment", "read_object", "read_objects_meta",
]
