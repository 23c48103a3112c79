"""Partial-view training clouds: what depth cameras see of each training shape, with labels.

A robot sees an object from a few cameras, never its whole surface; the self-occluded side and
the side on the table are missing. A student trained only on complete surface samples meets such
clouds out of distribution. This module renders, for every shape of a label set, ``views``
partial clouds from its procedural mesh and labels them with the same teacher keypoints as the
complete cloud (so a channel whose keypoint is hidden marks the visible points nearest to it).

View kinds, cycled over a shape's views:

- ``ring``: four cameras 90 degrees apart on a ring about a random "up" axis, 10 to 40 degrees
  above its horizon, as the simulator's four table-corner cameras see an object;
- ``single``: one camera from a random direction;
- ``table``: a ``ring`` whose up axis is that of one of the mesh's stable rest poses on a
  plane (drawn with its probability, :func:`rest_up_directions`), so the side the object rests
  on is the side that is missing, as for an object lying on the simulator's table.

The views are stored beside (not inside) the label set and are tied to it by its fingerprints;
:class:`useek.training.student.StudentTask` mixes them with the complete clouds.
"""

from __future__ import annotations

import io
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from useek.checks import check_fields
from useek.training.checkpoints import CheckpointError, atomic_write_bytes, atomic_write_json, read_json
from useek.training.labels import LabelSet, expand_keypoints, keypoint_masks

VIEWS_ARRAYS = "views.npz"
VIEWS_META = "views.json"
VIEW_KINDS = ("ring", "single", "table")
#: Elevation range (radians) of the ring cameras above the object's horizon.
RING_ELEVATION = (np.deg2rad(10.0), np.deg2rad(40.0))
#: A rendered view with fewer points than this is replaced by the next attempt.
MIN_VIEW_POINTS = 64


def ring_directions(rng: np.random.Generator, count: int = 4, elevation: tuple[float, float] = RING_ELEVATION, up: np.ndarray | None = None) -> np.ndarray:
    """``count`` unit directions (object -> camera), evenly spaced in azimuth on a ring about
    ``up`` (default: a random axis), at one random elevation in ``elevation`` above the ring's plane."""
    up = rng.normal(size=3) if up is None else np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    a = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    e = rng.uniform(*elevation)
    az = rng.uniform(0.0, 2 * np.pi) + 2 * np.pi * np.arange(count) / count
    d = np.cos(e) * (np.cos(az)[:, None] * a + np.sin(az)[:, None] * b) + np.sin(e) * up
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def rest_up_directions(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(ups (P, 3), probabilities (P,))``: the upward direction, in the mesh's frame, of each
    stable pose of the mesh resting on a horizontal plane, with the probability that a random
    drop ends in it (``trimesh.Trimesh.compute_stable_poses``), most probable first.

    Raises:
        ValueError: the mesh has no stable pose (e.g. it is degenerate).
    """
    import trimesh
    from scipy.spatial import QhullError

    try:
        transforms, probabilities = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces), process=False).compute_stable_poses()
    except QhullError as exc:  # a flat or degenerate mesh has no convex hull
        raise ValueError(f"the mesh has no stable rest pose: its convex hull is degenerate ({str(exc).splitlines()[0]})") from exc
    if len(transforms) == 0 or not np.sum(probabilities) > 0:
        raise ValueError("the mesh has no stable rest pose")
    ups = np.asarray(transforms)[:, 2, :3]  # a pose maps the mesh to the plane's frame (z up): up = R^T e_z
    return ups / np.linalg.norm(ups, axis=1, keepdims=True), np.asarray(probabilities, dtype=np.float64) / np.sum(probabilities)


def view_directions_of(kind: str, rng: np.random.Generator, rest: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The camera directions of one view of ``kind`` (see the module docstring); a ``table``
    view needs the mesh's ``rest`` poses (:func:`rest_up_directions`).

    Raises:
        ValueError: unknown kind, or a ``table`` view without rest poses.
    """
    if kind == "ring":
        return ring_directions(rng)
    if kind == "single":
        v = rng.normal(size=(1, 3))
        return v / np.linalg.norm(v)
    if kind == "table":
        if rest is None:
            raise ValueError("a table view needs the mesh's rest poses (rest_up_directions)")
        ups, probabilities = rest
        return ring_directions(rng, up=ups[rng.choice(len(ups), p=probabilities)])
    raise ValueError(f"view kind must be one of {VIEW_KINDS}, got {kind!r}")


def render_partial_view(
    vertices: np.ndarray, faces: np.ndarray, kind: str, n_points: int, rng: np.random.Generator, attempts: int = 4, rest: tuple[np.ndarray, np.ndarray] | None = None
) -> np.ndarray:
    """A partial cloud (n_points, 3) of a mesh seen as a view of ``kind`` (mesh units), brought
    to ``n_points`` by :func:`~useek.geometry.sampling.resample_cloud` (after a uniform random
    subset of ``4 n_points`` pixels, which makes the FPS several times faster). A ``table``
    view uses the mesh's ``rest`` poses, computed here when not given.

    Raises:
        ValueError: no attempt saw at least ``MIN_VIEW_POINTS`` points of the mesh.
    """
    from useek.geometry.sampling import resample_cloud
    from useek.sim.cameras import render_mesh_views

    if kind == "table" and rest is None:
        rest = rest_up_directions(vertices, faces)
    for _ in range(attempts):
        try:
            cloud = render_mesh_views(vertices, faces, view_directions_of(kind, rng, rest))
        except ValueError:
            continue
        if cloud.shape[0] >= MIN_VIEW_POINTS:
            if cloud.shape[0] > 4 * n_points:
                cloud = cloud[np.sort(rng.choice(cloud.shape[0], 4 * n_points, replace=False))]
            return cloud[resample_cloud(cloud, n_points)]
    raise ValueError(f"{attempts} {kind} views of the mesh saw fewer than {MIN_VIEW_POINTS} points")


def view_masks(full_points: np.ndarray, view_points: np.ndarray, teacher_keypoints: np.ndarray, expansion: float, threshold: float) -> np.ndarray:
    """Masks (N, K) of a partial view: the teacher keypoints are expanded about the *complete*
    cloud's centroid (as for the complete cloud's labels), then thresholded on the view's points
    (the nearest visible point of each channel is always positive)."""
    kp = expand_keypoints(full_points, teacher_keypoints, expansion)
    return keypoint_masks(view_points, kp, expansion=1.0, threshold=threshold)


@dataclass
class ViewSettings:
    """How a view set was made; tied to its label set by the fingerprints."""

    labels_dir: str
    teacher_fingerprint: str
    data_fingerprint: str
    data_root: str
    views: int
    kinds: list[str]
    seed: int

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass
class ViewSet:
    """``views`` partial clouds per shape of a label set, with their masks."""

    settings: ViewSettings
    model_ids: np.ndarray  # (S,), in the label set's order
    points: np.ndarray  # (S, V, N, 3) float32, KeypointNet frame
    masks: np.ndarray  # (S, V, N, K) bool

    def check_matches(self, labels: LabelSet) -> None:
        """Refuse a view set made from another label set.

        Raises:
            CheckpointError: other shapes, teacher or cloud size.
        """
        ls = labels.settings
        if (self.settings.teacher_fingerprint, self.settings.data_fingerprint) != (ls.teacher_fingerprint, ls.data_fingerprint):
            raise CheckpointError("the partial views were made from another label set (teacher or data fingerprint differs); run `useek label-views` again")
        if list(self.model_ids) != list(labels.model_ids) or self.masks.shape[2:] != labels.masks.shape[1:]:
            raise CheckpointError(f"the partial views ({self.masks.shape}) do not match the label set ({labels.masks.shape})")

    def save(self, out: Path) -> None:
        """Write ``views.npz`` and ``views.json`` atomically."""
        buffer = io.BytesIO()
        np.savez_compressed(buffer, model_ids=self.model_ids, points=self.points.astype(np.float32), masks=self.masks)
        atomic_write_bytes(Path(out) / VIEWS_ARRAYS, buffer.getvalue())
        atomic_write_json(
            Path(out) / VIEWS_META,
            {"settings": asdict(self.settings), "shapes": int(len(self.model_ids)), "positive_rate_per_channel": [float(v) for v in self.masks.mean(axis=(0, 1, 2))]},
        )

    @classmethod
    def load(cls, path: Path) -> ViewSet:
        """Read a view set written by :meth:`save`.

        Raises:
            CheckpointError: missing, foreign, corrupted or inconsistent files.
        """
        path = Path(path)
        meta = read_json(path / VIEWS_META, "partial-view description")
        try:
            settings = ViewSettings(**meta["settings"])
        except (KeyError, TypeError) as exc:
            raise CheckpointError(f"{path / VIEWS_META} is not a useek partial-view description: {exc}") from exc
        try:
            with np.load(path / VIEWS_ARRAYS, allow_pickle=False) as z:
                arrays = {k: z[k] for k in ("model_ids", "points", "masks")}
        except (OSError, ValueError, KeyError) as exc:
            raise CheckpointError(f"partial-view arrays {path / VIEWS_ARRAYS} are missing or corrupted: {exc}") from exc
        S, V, N, _ = arrays["masks"].shape
        if arrays["points"].shape != (S, V, N, 3) or len(arrays["model_ids"]) != S or V != settings.views:
            raise CheckpointError(f"partial-view set {path} is inconsistent: masks {arrays['masks'].shape}, points {arrays['points'].shape}")
        return cls(settings=settings, **arrays)


def render_views(data_root: Path, class_id: str, model_ids, views: int, kinds: tuple[str, ...], n_points: int, rng: np.random.Generator, progress: bool = False) -> np.ndarray:
    """``(shapes, views, n_points, 3)``: partial clouds of each generated shape's mesh in its
    cloud's frame, view ``v`` of kind ``kinds[v % len(kinds)]``, drawn from ``rng`` in order.

    Raises:
        FileNotFoundError: a shape's mesh is missing under ``data_root``.
    """
    from useek.data.synthetic.dataset import procedural_mesh

    ids = [str(m) for m in model_ids]
    points = np.zeros((len(ids), views, n_points, 3), dtype=np.float32)
    iterator = range(len(ids))
    if progress:
        from rich.progress import track

        iterator = track(iterator, description="rendering views", transient=True)
    for s in iterator:
        mesh = procedural_mesh(data_root, class_id, ids[s])
        rest = rest_up_directions(mesh.vertices, mesh.faces) if "table" in kinds else None
        for v in range(views):
            points[s, v] = render_partial_view(mesh.vertices, mesh.faces, kinds[v % len(kinds)], n_points, rng, rest=rest)
    return points


def make_views(labels_dir: Path, data_root: Path, views: int = 3, kinds: tuple[str, ...] = ("ring", "ring", "single"), seed: int = 0, progress: bool = True) -> ViewSet:
    """Render and label ``views`` partial clouds of every shape of the label set in
    ``labels_dir`` (view ``v`` has kind ``kinds[v % len(kinds)]``).

    Raises:
        ValueError: no views asked, an unknown kind, or a category without procedural meshes.
        FileNotFoundError: a shape's mesh is missing under ``data_root``.
    """
    from useek.data.categories import get_category

    if views < 1:
        raise ValueError(f"views must be at least 1, got {views}")
    bad = [k for k in kinds if k not in VIEW_KINDS]
    if bad or not kinds:
        raise ValueError(f"view kinds must be among {VIEW_KINDS}, got {list(kinds)}")
    labels = LabelSet.load(Path(labels_dir))
    ls = labels.settings
    category = get_category(ls.category)
    if not category.procedural:
        raise ValueError(f"partial views are rendered from meshes; {ls.category!r} has no procedural generator")
    S, N, K = labels.masks.shape
    points = render_views(data_root, category.class_id, labels.model_ids, views, tuple(kinds), N, np.random.default_rng(seed), progress)
    masks = np.zeros((S, views, N, K), dtype=bool)
    for s in range(S):
        for v in range(views):
            masks[s, v] = view_masks(labels.points[s], points[s, v], labels.teacher_keypoints[s], ls.expansion, ls.threshold)
    settings = ViewSettings(
        labels_dir=str(labels_dir),
        teacher_fingerprint=ls.teacher_fingerprint,
        data_fingerprint=ls.data_fingerprint,
        data_root=str(data_root),
        views=int(views),
        kinds=list(kinds),
        seed=int(seed),
    )
    return ViewSet(settings, np.asarray(labels.model_ids), points, masks)


__all__ = ["VIEW_KINDS", "ViewSet", "ViewSettings", "make_views", "render_partial_view", "render_views", "rest_up_directions", "ring_directions", "view_directions_of", "view_masks"]
