"""NDF training: occupancy of query points near and away from each procedural mesh.

Labels are computed once per data set and cached in the run folder (``occupancy.npz``, keyed by
the data fingerprint). Procedural shapes are unions of convex parts (the simulator's collision
bodies are exactly these parts), so a query is inside when it is inside any part's half-spaces:
an exact test, about two orders of magnitude faster than ray-parity ``trimesh.contains`` on the
union mesh (which stays the path for any other watertight mesh). Each
shape's cloud and queries are normalised together (centroid, largest point norm), so the network
learns in the frame it is used in. Plugs into :func:`useek.training.loop.fit`.

With ``partial_views`` > 0 every shape also gets that many four-camera ring views (what the
simulator's cameras see; rendered once and cached as ``views_<V>.npz``; with ``view_kind``
"table" the rings are about the up axis of one of the shape's stable rest poses, as an object
lying on the simulator's table is seen, cached as ``views_table_<V>.npz``), and each time a shape is
drawn one of its ``1 + V`` clouds is drawn uniformly, as for the student. The occupancy labels
stay those of the whole shape; the queries are normalised with the drawn cloud's own centroid
and scale, as they are at test time.

With ``consistency`` > 0 (not in the original NDF) the loss also pulls the drawn view's
descriptors toward the complete cloud's at the same queries (:func:`occupancy_loss`): the pose
search matches descriptors of two camera views of an object, and an occupancy loss alone does
not ask the field to agree across views.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from useek.checks import check_fields
from useek.baselines.ndf.model import NDFConfig, NDFNet, centred_descriptor_gap, contrastive_descriptor_gap, descriptor_gap
from useek.data.categories import get_category
from useek.data.keypointnet import load_category
from useek.geometry.normalization import Normalization, normalize_unit_sphere
from useek.provenance import portable_path
from useek.training.checkpoints import array_fingerprint

OCCUPANCY_FILE = "occupancy.npz"


#: Partial-view kinds of an NDF run (:mod:`useek.training.views`): rings about a random axis, or
#: about a stable rest pose's up axis.
NDF_VIEW_KINDS = ("ring", "table")


def views_file(count: int, kind: str = "ring") -> str:
    """The cache file name of ``count`` views of ``kind`` per shape: one file per kind and count,
    so scoring a run on other views (``useek ndf evaluate --views N``) never replaces its
    training views."""
    return f"views_{count}.npz" if kind == "ring" else f"views_{kind}_{count}.npz"


def convex_parts_contain(parts: list[np.ndarray], queries: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
    """``(M,) bool``: which queries lie inside the union of the convex hulls of ``parts`` (each
    an (n, 3) vertex array)."""
    from scipy.spatial import ConvexHull

    Q = np.asarray(queries, dtype=np.float64)
    inside = np.zeros(len(Q), dtype=bool)
    for vertices in parts:
        eq = ConvexHull(np.asarray(vertices, dtype=np.float64)).equations  # normal . x + offset <= 0 inside
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        todo = ~inside & np.all((Q >= lo - tolerance) & (Q <= hi + tolerance), axis=1)
        if todo.any():
            inside[todo] = np.all(Q[todo] @ eq[:, :3].T + eq[:, 3] <= tolerance, axis=1)
    return inside


SAMPLING = "near surface 2 % + uniform in the bounding cube"  # part of the label cache key
#: the view-consistency term's gap, by NDFSettings.consistency_gap
#: the consistency term's gaps, each ``gap(descriptors, reference, positions) -> (B,)`` with the
#: queries' positions in the complete cloud's normalised frame (the pointwise gaps ignore them)
CONSISTENCY_GAPS: dict[str, Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]] = {
    "relative": lambda descriptors, reference, positions: descriptor_gap(descriptors, reference),
    "centred": lambda descriptors, reference, positions: centred_descriptor_gap(descriptors, reference),
    "contrastive": contrastive_descriptor_gap,
}


def occupancy_samples(mesh, count: int, rng: np.random.Generator, near_std: float = 0.02, parts: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(queries (count, 3), inside (count,) bool)``: half near the surface (Gaussian offsets of
    ``near_std`` x the bounding-box diagonal), half uniform in the bounding volume, as in the
    original NDF: the cube about the bounding box's centre whose side is the largest extent
    enlarged by 20 % (a thin shape's tight box would leave most of the space the pose search
    queries unseen). Inside is the union of the convex ``parts`` (vertex arrays) when given, else
    ``mesh.contains``."""
    import trimesh

    lo, hi = mesh.bounds
    diag = float(np.linalg.norm(hi - lo))
    half = count // 2
    surface, _ = trimesh.sample.sample_surface(mesh, half, seed=int(rng.integers(2**31)))
    near = surface + rng.normal(0.0, near_std * diag, size=surface.shape)
    centre, side = (lo + hi) / 2, 1.2 * float(np.max(hi - lo))
    far = centre + rng.uniform(-side / 2, side / 2, size=(count - half, 3))
    queries = np.concatenate([near, far])
    return queries, convex_parts_contain(parts, queries) if parts is not None else mesh.contains(queries)


def procedural_occupancy_input(data_root: Path, class_id: str, model_id: str) -> tuple[object, list[np.ndarray]]:
    """The union mesh and the convex parts' vertices of a procedural shape, both in the
    KeypointNet frame of its cloud."""
    from useek.data.synthetic.dataset import load_procedural_parts, procedural_mesh

    parts, meta = load_procedural_parts(data_root, class_id, model_id)
    norm = meta["normalization"]
    centre, scale = np.asarray(norm["center"], dtype=np.float64), float(norm["scale"])
    return procedural_mesh(data_root, class_id, model_id), [(np.asarray(p.vertices) - centre) / scale for p in parts]


def metres_per_unit(data_root: Path, class_id: str, model_id: str) -> float:
    """Metres per unit of a procedural shape's cloud frame (its mesh metadata's normalisation)."""
    from useek.data.synthetic.dataset import procedural_meta

    return float(procedural_meta(data_root, class_id, model_id)["normalization"]["scale"])


def input_normalization(points: np.ndarray, radius: float | None, metres: float | None) -> tuple[np.ndarray, Normalization]:
    """A training cloud (cloud-frame units) normalised as the network will see it at run time
    (:func:`useek.baselines.ndf.model.normalize`): to the unit sphere when ``radius`` is None,
    else centred and divided by ``radius`` metres, ``metres`` being the metres per cloud unit."""
    if radius is None:
        return normalize_unit_sphere(points)
    if metres is None or not metres > 0:
        raise ValueError(f"a fixed input radius needs the cloud's metres per unit, got {metres}")
    norm = Normalization(center=np.asarray(points, dtype=np.float64).mean(axis=0), scale=radius / metres)
    return norm.apply(points), norm


@dataclass
class NDFSettings:
    """What defines an NDF run besides the optimiser."""

    category: str
    n_points: int = 512
    queries: int = 1024
    samples_per_shape: int = 4096
    partial_views: int = 0
    # the kind of those views: "ring" (about a random axis) or "table" (about a rest pose's up axis)
    view_kind: Literal["ring", "table"] = "ring"
    model: NDFConfig = field(default_factory=NDFConfig)
    # weight of the view-consistency term of occupancy_loss (0: the original NDF's loss alone)
    consistency: float = 0.0
    # its gap: "relative" (descriptor_gap), "centred" (centred_descriptor_gap, which a shared
    # descriptor offset cannot lower) or "contrastive" (contrastive_descriptor_gap: each query's
    # complete-cloud descriptor must be the view's nearest among those of far queries)
    consistency_gap: Literal["relative", "centred", "contrastive"] = "relative"
    # weight of a penalty on the drawn cloud's mean squared descriptor (0: none; not in the
    # original NDF): holds the descriptors' size, which the consistency terms otherwise grow
    descriptor_decay: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self)
        if self.partial_views < 0:
            raise ValueError(f"partial_views must be >= 0, got {self.partial_views}")
        if not self.consistency >= 0:
            raise ValueError(f"consistency must be a weight >= 0, got {self.consistency}")
        if not self.descriptor_decay >= 0:
            raise ValueError(f"descriptor_decay must be a weight >= 0, got {self.descriptor_decay}")
        if self.view_kind not in NDF_VIEW_KINDS:
            raise ValueError(f"view_kind must be one of {list(NDF_VIEW_KINDS)}, got {self.view_kind!r}")
        if self.consistency_gap not in CONSISTENCY_GAPS:
            raise ValueError(f"consistency_gap must be one of {list(CONSISTENCY_GAPS)}, got {self.consistency_gap!r}")
        if self.consistency > 0 and self.partial_views == 0:
            raise ValueError("a view-consistency weight needs ring views to compare: partial_views > 0 (useek ndf train --partial-views)")
        if not get_category(self.category).procedural:
            raise ValueError(f"NDF needs meshes for occupancy labels; {self.category!r} has no procedural generator")


class NDFTask:
    """A :class:`~useek.training.loop.TrainingTask` for the NDF occupancy network."""

    kind = "ndf"

    def __init__(self, data_root: Path, settings: NDFSettings, cache_dir: Path | None = None, init: Path | None = None) -> None:
        """``init``: an NDF run of the same category and network whose weights the new network
        starts from (fine-tuning; the optimiser starts afresh).

        Raises:
            ValueError: no training shapes; ``init`` is not a run of this category and network
                (:class:`~useek.training.checkpoints.CheckpointError`).
        """
        from useek.geometry.sampling import resample_cloud

        self.data_root = Path(data_root)
        self.settings = settings
        self.init, self._init_state = None, None
        if init is not None:
            source, _ = load_ndf(Path(init), settings.category)
            if source.config != settings.model:
                from useek.training.checkpoints import CheckpointError

                raise CheckpointError(f"{init}: its network {source.config.to_dict()} differs from this run's {settings.model.to_dict()}")
            self.init, self._init_state = Path(init), source.state_dict()
        class_id = get_category(settings.category).class_id
        splits = {s: list(load_category(self.data_root, settings.category, split=s, semantic_ids=None).shapes) for s in ("train", "val")}
        self.n_train, self.n_val = len(splits["train"]), len(splits["val"])
        if self.n_train == 0:
            raise ValueError(f"no training shapes of {settings.category!r} under {self.data_root}")
        ids = [sh.model_id for s in ("train", "val") for sh in splits[s]]
        self.fingerprint = array_fingerprint("|".join(ids), str(settings.samples_per_shape), "convex-parts occupancy", SAMPLING)
        shapes = splits["train"] + splits["val"]

        def label() -> dict[str, np.ndarray]:
            rng = np.random.default_rng(0)
            qs, ins = [], []
            for sh in shapes:
                mesh, parts = procedural_occupancy_input(self.data_root, class_id, sh.model_id)
                q, i = occupancy_samples(mesh, settings.samples_per_shape, rng, parts=parts)
                qs.append(q)
                ins.append(i)
            return {"queries": np.stack(qs).astype(np.float32), "inside": np.stack(ins)}

        occupancy = cached_arrays(Path(cache_dir) / OCCUPANCY_FILE if cache_dir is not None else None, self.fingerprint, label)
        queries, inside = occupancy["queries"], occupancy["inside"]
        views = cached_views(self.data_root, class_id, shapes, settings.partial_views, settings.n_points, cache_dir, kind=settings.view_kind) if settings.partial_views else None
        clouds, normed_queries = [], []
        for j, sh in enumerate(shapes):
            P = sh.points[resample_cloud(sh.points, settings.n_points)]
            variants = [P] + (list(views[j]) if views is not None else [])
            metres = None if settings.model.radius is None else metres_per_unit(self.data_root, class_id, sh.model_id)
            per_shape = [input_normalization(V, settings.model.radius, metres) for V in variants]
            clouds.append(np.stack([Pn for Pn, _ in per_shape]))
            normed_queries.append(np.stack([norm.apply(queries[j]) for _, norm in per_shape]))
        clouds_t = torch.tensor(np.stack(clouds), dtype=torch.float32)  # (shapes, 1 + V, n_points, 3)
        q_t = torch.tensor(np.stack(normed_queries), dtype=torch.float32)  # (shapes, 1 + V, samples, 3)
        occ_t = torch.from_numpy(inside.astype(np.float32))
        n = self.n_train
        self.data = {
            "train": (clouds_t[:n], q_t[:n], occ_t[:n]),
            "val": (clouds_t[n:], q_t[n:], occ_t[n:]),
        }

    def build_model(self) -> NDFNet:
        model = NDFNet(self.settings.model)
        if self._init_state is not None:
            model.load_state_dict(self._init_state)
        return model

    def batch(self, split: str, indices: torch.Tensor, generator: torch.Generator) -> dict[str, Any]:
        clouds, queries, occ = self.data[split]
        pick = torch.randint(0, queries.shape[2], (len(indices), self.settings.queries), generator=generator)
        if clouds.shape[1] > 1:
            variant = torch.randint(0, clouds.shape[1], (len(indices),), generator=generator)
        else:  # no draw: complete-cloud runs keep their random stream
            variant = torch.zeros(len(indices), dtype=torch.long)
        rows = indices[:, None]
        batch = {"points": clouds[indices, variant], "queries": queries[rows, variant[:, None], pick], "occupancy": occ[rows, pick]}
        if self.settings.consistency > 0:  # the same queries seen from the complete cloud (no extra draws)
            batch |= {"complete_points": clouds[indices, 0], "complete_queries": queries[rows, 0, pick]}
        return batch

    def loss(self, model: torch.nn.Module, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        s = self.settings
        return occupancy_loss(model, batch, s.consistency, s.consistency_gap, s.descriptor_decay)

    def run_config(self) -> dict[str, Any]:
        s = self.settings
        return {
            "kind": self.kind,
            "category": s.category,
            "n_points": s.n_points,
            "queries": s.queries,
            "samples_per_shape": s.samples_per_shape,
            "sampling": SAMPLING,
            "partial_views": s.partial_views,
            **({"view_kind": s.view_kind} if s.view_kind != "ring" else {}),
            "normalization": "unit_sphere" if s.model.radius is None else f"centred, divided by {s.model.radius} m",
            # recorded only when used, as runs made before the option were: they still resume
            **({"consistency": s.consistency} if s.consistency > 0 else {}),
            **({"consistency_gap": s.consistency_gap} if s.consistency_gap != "relative" else {}),
            **({"descriptor_decay": s.descriptor_decay} if s.descriptor_decay > 0 else {}),
            **({"init": portable_path(self.init)} if self.init is not None else {}),
            "model": s.model.to_dict(),
            "data": {"root": str(self.data_root), "fingerprint": self.fingerprint, "n_train": self.n_train, "n_val": self.n_val},
        }


def occupancy_loss(
    model: torch.nn.Module,
    batch: dict[str, torch.Tensor],
    consistency: float = 0.0,
    gap: Literal["relative", "centred", "contrastive"] = "relative",
    descriptor_decay: float = 0.0,
) -> tuple[torch.Tensor, dict[str, float]]:
    """``(BCE, {"accuracy", "iou"})`` of the occupancy logits of ``batch["queries"]`` (B, M, 3)
    on the latents of ``batch["points"]`` (B, N, 3) against ``batch["occupancy"]`` (B, M, 0/1).

    With ``consistency`` > 0 the loss adds ``consistency`` times the mean ``gap`` (a key of
    :data:`CONSISTENCY_GAPS`: :func:`~useek.baselines.ndf.model.descriptor_gap`,
    :func:`~useek.baselines.ndf.model.centred_descriptor_gap` or
    :func:`~useek.baselines.ndf.model.contrastive_descriptor_gap`, the last with the queries'
    positions in the complete cloud's frame) of the drawn cloud's descriptors from those
    of ``batch["complete_points"]`` at the same queries (``batch["complete_queries"]``, normalised
    by the complete cloud), the complete cloud's held fixed (no gradient): every view is pulled
    toward what the whole shape gives, so two views of a shape agree. The gap is logged as
    ``"descriptor_gap"`` (for the pointwise gaps 0 where the drawn cloud is the complete one).

    With ``descriptor_decay`` > 0 it adds ``descriptor_decay`` times the drawn cloud's mean
    squared descriptor at its queries (logged as ``"descriptor_square"``): a scale-free gap can
    be met in directions the occupancy head does not read, which grows the last layers a hundred
    times (docs/results/ndf/README.md); the decay makes that growth cost."""
    latent = model.encode(batch["points"])
    logits, descriptors = model.decode(latent, batch["queries"])
    loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, batch["occupancy"])
    inside = batch["occupancy"] > 0.5
    accuracy = ((logits > 0) == inside).float().mean()
    metrics = {"accuracy": float(accuracy), "iou": float(occupancy_iou(logits > 0, inside).mean())}
    if consistency > 0 or descriptor_decay > 0:  # the loss is no longer the BCE alone
        metrics["bce"] = float(loss.detach())
    if consistency > 0:
        if "complete_points" not in batch:
            raise ValueError("a view-consistency weight needs the batch's complete_points and complete_queries")
        with torch.no_grad():
            reference = model.descriptors(model.encode(batch["complete_points"]), batch["complete_queries"])
        term = CONSISTENCY_GAPS[gap](descriptors, reference, batch["complete_queries"]).mean()
        metrics["descriptor_gap"] = float(term.detach())
        loss = loss + consistency * term
    if descriptor_decay > 0:
        square = descriptors.square().mean()
        metrics["descriptor_square"] = float(square.detach())
        loss = loss + descriptor_decay * square
    return loss, metrics


def occupancy_iou(predicted: torch.Tensor, inside: torch.Tensor) -> torch.Tensor:
    """``(B,)`` intersection over union of boolean occupancies (B, M) of the same queries (1 where
    both are empty)."""
    inter = (predicted & inside).sum(dim=-1).double()
    union = (predicted | inside).sum(dim=-1).double()
    return torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(union))


def evaluate_occupancy(model: NDFNet, task: NDFTask, split: str = "val", batch_size: int = 8, inputs: Literal["complete", "views"] = "complete") -> dict[str, float]:
    """Occupancy metrics of ``model`` on every stored query of every ``split`` shape: mean
    per-shape IoU, accuracy and BCE, beside the label prior (inside rate, the BCE of always
    predicting it, the accuracy of always answering "outside"), and the median second and third
    singular values of the shapes' latents relative to the first
    (:func:`~useek.baselines.ndf.model.latent_singular_values`).

    ``inputs`` is what the encoder reads: ``"complete"`` clouds, or ``"views"``, each of the task's
    partial views (``partial_views`` > 0) in turn, with the queries normalised by that view, as at
    test time (the labels stay the whole shape's; every view counts as one sample). With views it
    also gives ``descriptor_gap``: the mean :func:`~useek.baselines.ndf.model.descriptor_gap` of
    each view's descriptors from the complete cloud's at the same queries (how far the field
    depends on the view; the pose search needs it small)."""
    from useek.baselines.ndf.model import latent_singular_values

    clouds, queries, occ = task.data[split]
    if len(clouds) == 0:
        raise ValueError(f"the {split!r} split has no shapes")
    if inputs == "complete":
        columns = [0]
    elif inputs == "views":
        columns = list(range(1, clouds.shape[1]))
        if not columns:
            raise ValueError("inputs='views' needs a task built with partial_views > 0")
    else:
        raise ValueError(f"inputs must be 'complete' or 'views', got {inputs!r}")
    ious, correct, bce, svs, gaps = [], 0.0, 0.0, [], []
    model = model.eval()
    with torch.no_grad():
        for column in columns:
            for start in range(0, len(clouds), batch_size):
                P, Q, O = clouds[start : start + batch_size, column], queries[start : start + batch_size, column], occ[start : start + batch_size]
                latent = model.encode(P)
                logits, descriptors = model.decode(latent, Q)
                if column > 0:
                    reference = model.descriptors(model.encode(clouds[start : start + batch_size, 0]), queries[start : start + batch_size, 0])
                    gaps.append(descriptor_gap(descriptors, reference))
                ious.append(occupancy_iou(logits > 0, O > 0.5))
                correct += float(((logits > 0) == (O > 0.5)).double().sum())
                bce += float(torch.nn.functional.binary_cross_entropy_with_logits(logits, O, reduction="sum"))
                svs.append(latent_singular_values(latent))
    n = occ.numel() * len(columns)
    rate = float(occ.double().mean())
    sv = torch.cat(svs).median(dim=0).values
    return {
        "iou": float(torch.cat(ious).mean()),
        "accuracy": correct / n,
        "bce": bce / n,
        "inside_rate": rate,
        "prior_bce": float(-(rate * np.log(rate) + (1 - rate) * np.log(1 - rate))) if 0 < rate < 1 else 0.0,
        "outside_accuracy": 1 - rate,
        "latent_s2": float(sv[1]),
        "latent_s3": float(sv[2]),
        "shapes": len(clouds),
        "clouds": len(clouds) * len(columns),
        **({"descriptor_gap": float(torch.cat(gaps).mean())} if gaps else {}),
    }


def cached_arrays(cache: Path | None, fingerprint: str, compute: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The arrays saved in ``cache`` (an ``.npz``) when its fingerprint is ``fingerprint``, else
    ``compute()``, saved there with the fingerprint (no cache when ``cache`` is None)."""
    if cache is not None and cache.is_file():
        with np.load(cache) as saved:
            if str(saved["fingerprint"]) == fingerprint:
                return {k: saved[k] for k in saved.files if k != "fingerprint"}
    arrays = compute()
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(cache, fingerprint=fingerprint, **arrays)
    return arrays


def cached_views(
    data_root: Path, class_id: str, shapes: list, count: int, n_points: int, cache_dir: Path | None = None, seed: int = 0, kind: str = "ring"
) -> np.ndarray:
    """``(shapes, count, n_points, 3)``: ``count`` four-camera views of ``kind`` (a key of
    :data:`NDF_VIEW_KINDS`) of each shape's mesh in its cloud's frame
    (:func:`useek.training.views.render_views`), seeded; cached in ``cache_dir`` under
    :func:`views_file`, keyed by the shapes, kind, count, size and seed.

    Raises:
        ValueError: an unknown kind.
    """
    from useek.training.views import render_views

    if kind not in NDF_VIEW_KINDS:
        raise ValueError(f"view kind must be one of {list(NDF_VIEW_KINDS)}, got {kind!r}")
    fingerprint = array_fingerprint("|".join(sh.model_id for sh in shapes), f"{kind} {count} {n_points} {seed}")
    cache = Path(cache_dir) / views_file(count, kind) if cache_dir is not None else None
    def render() -> dict[str, np.ndarray]:
        return {"views": render_views(data_root, class_id, [sh.model_id for sh in shapes], count, (kind,), n_points, np.random.default_rng(seed))}

    return cached_arrays(cache, fingerprint, render)["views"]


def load_ndf(run: Path, category: str | None = None) -> tuple[NDFNet, dict]:
    """``(NDFNet in eval mode, config)`` of an NDF run."""
    from useek.runs import load_run_model, read_run_config
    from useek.training.checkpoints import CheckpointError

    config = read_run_config(run, "ndf", category)
    try:
        model = NDFNet(NDFConfig.from_dict(config["model"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{run}: the NDF config is malformed: {exc}") from exc
    return load_run_model(run, model).eval(), config


__all__ = ["NDF_VIEW_KINDS", "NDFSettings", "NDFTask", "SAMPLING", "cached_arrays", "cached_views", "convex_parts_contain", "evaluate_occupancy", "load_ndf", "occupancy_iou", "occupancy_loss", "occupancy_samples", "procedural_occupancy_input", "views_file"]
