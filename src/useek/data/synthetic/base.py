"""Shared machinery of the procedural categories: the shape record, parameter draws, assembly
(union of the convex parts, keypoints projected onto the surface) and cloud sampling.

A generator draws its parameters with a :class:`ParamSampler`, builds convex parts into a
:class:`PartBuilder` together with the intended keypoint positions, and calls
:func:`assemble_shape`. All geometry is metric (metres) in the ShapeNet canonical frame (y up).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from useek.data.categories import get_category
from useek.data.records import KeypointShape
from useek.geometry.normalization import Normalization, normalize_bounding_box

ParamValue = float | int | str


@dataclass
class ProceduralShape:
    """One generated object.

    Attributes:
        category: category name (``"mug"``).
        seed: the seed it was generated from; the same seed gives the same shape.
        params: the drawn shape parameters (and a few derived sizes), JSON-serialisable.
        parts: closed convex parts in metres, canonical frame (the simulator's collision shapes).
        mesh: boolean union of ``parts``: the outer surface, without internal faces.
        keypoints: semantic id -> (3,) metric position on the surface of ``mesh``.
        part_labels: one label per part naming what it is (``"handle"``, ``"wing_left"``...).
    """

    category: str
    seed: int
    params: dict[str, ParamValue]
    parts: list[trimesh.Trimesh]
    mesh: trimesh.Trimesh
    keypoints: dict[int, np.ndarray]
    part_labels: list[str] = field(default_factory=list)

    @property
    def class_id(self) -> str:
        """ShapeNet synset id of the category."""
        return get_category(self.category).class_id

    def keypoint_array(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ids (G,), positions (G, 3))`` sorted by semantic id."""
        ids = np.array(sorted(self.keypoints), dtype=np.int64)
        return ids, np.stack([self.keypoints[int(i)] for i in ids]).astype(np.float64)


class ParamSampler:
    """Draws named shape parameters from a seeded generator and records them.

    Every draw is stored in :attr:`params` under its name (booleans as 0/1 ints), so a shape's
    parameters can be written next to it and compared between seeds.
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.params: dict[str, ParamValue] = {}

    def uniform(self, name: str, low: float, high: float) -> float:
        """A float uniform in ``[low, high]``."""
        value = float(self.rng.uniform(low, high))
        self.params[name] = value
        return value

    def integer(self, name: str, low: int, high: int) -> int:
        """An int uniform in ``[low, high]`` (both included)."""
        value = int(self.rng.integers(low, high + 1))
        self.params[name] = value
        return value

    def choice(self, name: str, options: Sequence[str], weights: Sequence[float] | None = None) -> str:
        """One of ``options`` (optionally weighted)."""
        p = None if weights is None else np.asarray(weights, dtype=np.float64) / float(np.sum(weights))
        value = str(options[int(self.rng.choice(len(options), p=p))])
        self.params[name] = value
        return value

    def flag(self, name: str, probability: float) -> bool:
        """True with ``probability``; stored as 0/1."""
        value = bool(self.rng.random() < probability)
        self.params[name] = int(value)
        return value

    def record(self, name: str, value: ParamValue) -> ParamValue:
        """Store a derived value (a size computed from other draws)."""
        self.params[name] = float(value) if isinstance(value, (float, np.floating)) else value
        return value


class PartBuilder:
    """Collects labelled convex parts and intended keypoint positions of one shape."""

    def __init__(self) -> None:
        self.parts: list[trimesh.Trimesh] = []
        self.labels: list[str] = []
        self.keypoints: dict[int, np.ndarray] = {}

    def add(self, label: str, *meshes: trimesh.Trimesh | Sequence[trimesh.Trimesh]) -> None:
        """Append parts (single meshes or lists of them) under ``label``."""
        for item in meshes:
            group = [item] if isinstance(item, trimesh.Trimesh) else list(item)
            for mesh in group:
                self.parts.append(mesh)
                self.labels.append(label)

    def keypoint(self, semantic_id: int, position: Sequence[float] | np.ndarray) -> None:
        """Set the intended position of ``semantic_id`` (projected onto the surface later)."""
        if semantic_id in self.keypoints:
            raise ValueError(f"keypoint id {semantic_id} set twice")
        self.keypoints[int(semantic_id)] = np.asarray(position, dtype=np.float64).reshape(3)


def union_mesh(parts: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Boolean union of ``parts`` with the manifold engine (the outer surface only).

    The parts are convex hulls built by :mod:`~useek.data.synthetic.parts`, closed by
    construction, so trimesh's (expensive) per-part volume check is skipped.
    """
    if len(parts) == 1:
        return parts[0].copy()
    mesh = trimesh.boolean.union(list(parts), engine="manifold", check_volume=False)
    return drop_slivers(mesh)


def drop_slivers(mesh: trimesh.Trimesh, min_volume: float = 1e-9) -> trimesh.Trimesh:
    """Remove degenerate pieces (< ``min_volume`` m^3, i.e. below a cubic millimetre) that a
    boolean can leave where thin edges of two parts touch."""
    pieces = mesh.split(only_watertight=False)
    if len(pieces) <= 1:
        return mesh
    with np.errstate(invalid="ignore", divide="ignore"):  # a sliver's volume can be exactly 0
        keep = [p for p in pieces if abs(p.volume) >= min_volume]
    if len(keep) == len(pieces) or not keep:
        return mesh
    return trimesh.util.concatenate(keep)


def closest_surface_points(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """The point of ``mesh``'s surface closest to each query (M, 3).

    Exact: the nearest vertex bounds the distance, every triangle whose bounding sphere comes
    closer than that bound is tested, all queries in one vectorised call.
    """
    Q = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tris = mesh.triangles
    centers = tris.mean(axis=1)
    radius = np.linalg.norm(tris - centers[:, None, :], axis=2).max(axis=1)
    bound, _ = cKDTree(mesh.vertices).query(Q)
    owner, cand = [], []
    for i, q in enumerate(Q):
        hits = np.flatnonzero(np.linalg.norm(centers - q, axis=1) - radius <= bound[i] + 1e-12)
        owner.append(np.full(hits.size, i))
        cand.append(hits)
    owner_a, cand_a = np.concatenate(owner), np.concatenate(cand)
    pts = trimesh.triangles.closest_point(tris[cand_a], Q[owner_a])
    dist = np.linalg.norm(pts - Q[owner_a], axis=1)
    out = np.empty_like(Q)
    for i in range(Q.shape[0]):
        mine = np.flatnonzero(owner_a == i)
        out[i] = pts[mine[np.argmin(dist[mine])]]
    return out


def required_ids(category: str) -> set[int]:
    """The semantic ids every generated shape of ``category`` carries exactly once."""
    return set(get_category(category).keypoint_names)


def assemble_shape(category: str, seed: int, sampler: ParamSampler, builder: PartBuilder) -> ProceduralShape:
    """Union the parts, project the intended keypoints onto the surface, check the ids.

    Raises:
        ValueError: the builder's keypoint ids are not exactly the category's ids.
    """
    wanted = required_ids(category)
    if set(builder.keypoints) != wanted:
        raise ValueError(
            f"{category}: keypoint ids {sorted(builder.keypoints)} differ from the category's {sorted(wanted)}"
        )
    mesh = union_mesh(builder.parts)
    ids = sorted(builder.keypoints)
    projected = closest_surface_points(mesh, np.stack([builder.keypoints[i] for i in ids]))
    keypoints = {int(i): projected[k] for k, i in enumerate(ids)}
    return ProceduralShape(
        category=category,
        seed=int(seed),
        params=dict(sampler.params),
        parts=list(builder.parts),
        mesh=mesh,
        keypoints=keypoints,
        part_labels=list(builder.labels),
    )


def sample_surface(mesh: trimesh.Trimesh, n_points: int, rng: np.random.Generator) -> np.ndarray:
    """``n_points`` (n, 3) uniformly on the surface: faces by area, then uniform barycentrics."""
    areas = np.asarray(mesh.area_faces, dtype=np.float64)
    faces = rng.choice(areas.shape[0], size=n_points, p=areas / areas.sum())
    r = rng.random((n_points, 2))
    flip = r.sum(axis=1) > 1.0
    r[flip] = 1.0 - r[flip]
    tri = mesh.triangles[faces]
    return tri[:, 0] + r[:, :1] * (tri[:, 1] - tri[:, 0]) + r[:, 1:] * (tri[:, 2] - tri[:, 0])


def claim_nearest(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Distinct indices (G,) of the ``points`` nearest to each target, claimed in order."""
    if targets.shape[0] > points.shape[0]:
        raise ValueError(f"need at least {targets.shape[0]} points, got {points.shape[0]}")
    k = min(points.shape[0], targets.shape[0] + 1)
    _, nbrs = cKDTree(points).query(targets, k=k)
    nbrs = np.asarray(nbrs).reshape(targets.shape[0], k)
    taken: set[int] = set()
    chosen = []
    for row in nbrs:
        idx = next(int(j) for j in row if int(j) not in taken)
        taken.add(idx)
        chosen.append(idx)
    return np.asarray(chosen, dtype=np.int64)


def sample_annotated_cloud(
    shape: ProceduralShape, n_points: int = 2048, seed: int = 0, model_id: str | None = None
) -> tuple[KeypointShape, Normalization]:
    """Sample a KeypointNet-style annotated cloud of ``shape``.

    ``n_points`` are drawn on the union surface (area-weighted, seeded by ``seed``); the sample
    nearest each keypoint is replaced by the exact keypoint (no two keypoints share a point);
    the cloud is then mapped to KeypointNet's frame (bounding-box centre 0, diagonal 1).

    Returns:
        ``(record, normalization)``: the float32 record (``points[point_indices] ==
        keypoints_xyz``) and the metric -> KeypointNet similarity.
    """
    category = get_category(shape.category)
    rng = np.random.default_rng(seed)
    points = sample_surface(shape.mesh, n_points, rng)
    ids, kps = shape.keypoint_array()
    idx = claim_nearest(points, kps)
    points[idx] = kps
    normalized, norm = normalize_bounding_box(points)
    cloud = normalized.astype(np.float32)
    record = KeypointShape(
        class_id=category.class_id,
        model_id=model_id if model_id is not None else f"{category.name}-{shape.seed:06d}",
        points=cloud,
        semantic_ids=ids,
        point_indices=idx,
        keypoints_xyz=cloud[idx].copy(),
    )
    return record, norm
