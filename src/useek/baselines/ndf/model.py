"""Neural Descriptor Fields (Simeonov et al. 2022): a Vector-Neuron PointNet encoder and an
occupancy decoder whose hidden activations are the descriptor of a 3D point.

Tensors of vector features are (B, C, 3, N). The encoder is SO(3)-equivariant: rotating the
input rotates every latent vector; translation and scale are removed by centring on the cloud's
centroid and dividing by its largest point norm. Its first layer reads, per point, the edge
vectors to its nearest neighbours (``x_j - x_i``, ``x_i``, ``x_i x x_j``), as the original's
does: vector neurons fed the point alone only ever hold multiples of that point, whose mean over
a centred cloud is zero, so such an encoder gives every shape the same (null) latent.

The decoder reads only rotation-invariant quantities of (query, latent): the dot products of the
query with every latent vector, its squared norm and the Gram matrix of the latent, so
descriptors of ``R q`` on the rotated cloud equal those of ``q`` on the original cloud. These dot
products are the full set of rotation-invariant scalars of (query, latent) under O(3).

A limit of any equivariant vector latent: the latent of a shape with an exact half-turn symmetry
is fixed by that half turn, so all its vectors lie on the symmetry axis. A mean over points also
shrinks a near-symmetric shape's small asymmetries (a blade edge against a spine) to a small
share of the latent: the first version, mean-pooled, gave a near-symmetric guitar a second
singular value at 4 % of the first. The latent therefore also pools with a vector-neuron max
(``pooling="mean+max"``, the default): per channel, the point feature furthest along a learned
direction, which an asymmetry picks at full size. :func:`latent_singular_values` measures it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import Tensor, nn

from useek.checks import check_fields

EPS = 1e-6
POOLINGS = ("mean", "mean+max")
WHITEN_EPS = 0.01


class VNLinear(nn.Module):
    """Channel mixing of vector features: ``(B, C_in, 3, ...) -> (B, C_out, 3, ...)``."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.randn(c_out, c_in) / c_in**0.5)

    def forward(self, x: Tensor) -> Tensor:
        return torch.einsum("oc,bc...->bo...", self.weight, x)


class VNLeakyReLU(nn.Module):
    """Vector-neuron ReLU: the component of each feature along a learned direction ``k = U x``
    is clipped where it points against ``k`` (``slope`` of it is kept)."""

    def __init__(self, channels: int, slope: float = 0.2) -> None:
        super().__init__()
        self.direction = VNLinear(channels, channels)
        self.slope = slope

    def forward(self, x: Tensor) -> Tensor:
        k = self.direction(x)
        dot = (x * k).sum(dim=2, keepdim=True)
        k_sq = (k * k).sum(dim=2, keepdim=True)
        clipped = x - (dot / (k_sq + EPS)) * k
        return self.slope * x + (1 - self.slope) * torch.where(dot >= 0, x, clipped)


class VNMaxPool(nn.Module):
    """Vector-neuron max pooling over points: ``(B, C, 3, N) -> (B, C, 3)``, per channel the
    point feature with the largest component along a learned direction ``k = W x`` (the choice
    is rotation-invariant, so the pooled vector is equivariant)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.direction = VNLinear(channels, channels)

    def forward(self, x: Tensor) -> Tensor:
        score = (x * self.direction(x)).sum(dim=2)  # (B, C, N)
        index = score.argmax(dim=-1)[:, :, None, None].expand(-1, -1, x.shape[2], 1)
        return x.gather(-1, index).squeeze(-1)


class VNBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.linear = VNLinear(c_in, c_out)
        self.act = VNLeakyReLU(c_out)

    def forward(self, x: Tensor) -> Tensor:
        return self.act(self.linear(x))


@dataclass(frozen=True)
class NDFConfig:
    """Sizes of the NDF network."""

    hidden: int = 64
    latent: int = 64
    decoder: tuple[int, ...] = (256, 256, 256, 256)
    neighbours: int = 16
    pooling: str = "mean+max"
    whitened: bool = True
    # the input scale: None scales each cloud so its farthest point is at 1; a length (metres)
    # divides every centred cloud by it, as the original NDF (clouds must then be in metres)
    radius: float | None = None

    def __post_init__(self) -> None:
        check_fields(self)
        if self.radius is not None and not self.radius > 0:
            raise ValueError(f"radius must be a positive length (metres) or None, got {self.radius}")
        if self.neighbours < 2:
            raise ValueError(f"the NDF encoder needs at least 2 neighbours per point, got {self.neighbours}")
        if self.pooling not in POOLINGS:
            raise ValueError(f"pooling must be one of {POOLINGS}, got {self.pooling!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["decoder"] = list(self.decoder)
        if self.radius is None:  # recorded as runs made before the option were: they still resume
            del d["radius"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> NDFConfig:
        if "neighbours" not in d:
            raise ValueError(
                "this NDF run predates the neighbourhood encoder (its encoder gave every shape the same latent); retrain it with `useek ndf train`"
            )
        # runs made before the max pooling and the whitened dots lack those entries: they had neither
        # and runs made before the fixed input scale normalised every cloud to the unit sphere
        radius = d.get("radius")
        return cls(
            int(d["hidden"]), int(d["latent"]), tuple(int(v) for v in d["decoder"]), int(d["neighbours"]), str(d.get("pooling", "mean")), bool(d.get("whitened", False)),
            None if radius is None else float(radius),
        )


def edge_features(points: Tensor, neighbours: int) -> Tensor:
    """``(B, 3, 3, N, k)`` vector features of each point's ``k`` nearest neighbours (itself
    excluded): ``x_j - x_i``, ``x_i`` and ``x_i x x_j``, all equivariant under rotations of
    ``points`` (B, N, 3)."""
    n = points.shape[1]
    if n <= neighbours:
        raise ValueError(f"the NDF encoder needs more than {neighbours} points per cloud, got {n}")
    index = torch.cdist(points, points).topk(neighbours + 1, dim=-1, largest=False).indices[..., 1:]  # (B, N, k)
    rows = torch.arange(points.shape[0], device=points.device)[:, None, None]
    xj = points[rows, index]  # (B, N, k, 3)
    xi = points[:, :, None, :].expand_as(xj)
    feats = torch.stack([xj - xi, xi, torch.cross(xi, xj, dim=-1)], dim=1)  # (B, 3, N, k, 3)
    return feats.permute(0, 1, 4, 2, 3)


def normalize(points: Tensor, radius: float | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """``(normalised points, centre (B, 1, 3), scale (B, 1, 1))`` of clouds (B, N, 3): centred on
    their centroids and divided by their farthest point's distance, or by ``radius`` when given
    (:attr:`NDFConfig.radius`)."""
    centre = points.mean(dim=1, keepdim=True)
    if radius is None:
        scale = (points - centre).norm(dim=-1, keepdim=True).amax(dim=1, keepdim=True).clamp_min(EPS)
    else:
        scale = torch.full((points.shape[0], 1, 1), float(radius), dtype=points.dtype)
    return (points - centre) / scale, centre, scale


class NDFNet(nn.Module):
    """``encode(points) -> latent (B, C, 3)``; ``descriptors(latent, queries)`` and
    ``occupancy_logits(latent, queries)`` on queries in the normalised frame."""

    def __init__(self, config: NDFConfig | None = None) -> None:
        super().__init__()
        self.config = config or NDFConfig()
        h, c = self.config.hidden, self.config.latent
        self.edge_block = VNBlock(3, h // 2)
        self.point_blocks = nn.ModuleList([VNBlock(h // 2, h), VNBlock(h, h)])
        self.global_block = VNBlock(2 * h, h)
        self.max_pool = VNMaxPool(h) if self.config.pooling == "mean+max" else None
        self.to_latent = VNLinear(2 * h if self.max_pool is not None else h, c)
        self._per_query = 2 * c + 1 if self.config.whitened else c + 1
        widths = [self._per_query + c * c, *self.config.decoder]
        self.decoder = nn.ModuleList(nn.Linear(a, b) for a, b in zip(widths[:-1], widths[1:]))
        self.occupancy = nn.Linear(widths[-1], 1)

    def encode(self, points: Tensor) -> Tensor:
        """Latent vectors (B, C, 3) of normalised clouds (B, N, 3)."""
        x = self.edge_block(edge_features(points, self.config.neighbours)).mean(dim=-1)  # (B, H, 3, N)
        for block in self.point_blocks:
            x = block(x)
        pooled = x.mean(dim=-1, keepdim=True).expand_as(x)
        x = self.global_block(torch.cat([x, pooled], dim=1))
        pooled = x.mean(dim=-1)
        if self.max_pool is not None:
            pooled = torch.cat([pooled, self.max_pool(x)], dim=1)
        latent = self.to_latent(pooled)
        # an invariant rescaling to unit RMS vector norm: a mean over a centred cloud is small at
        # first, which would leave the decoder's latent inputs near zero
        return latent / latent.square().sum(dim=-1).mean(dim=-1).add(1e-12).sqrt()[:, None, None]

    def _hidden(self, latent: Tensor, queries: Tensor) -> list[Tensor]:
        """Hidden activations of the decoder on ``[<z_c, q>, |q|^2, (whitened dots), vec(z z^T)]``.
        The whitened dots ``<z_c, (M + eps I)^-1 q>`` with ``M = Z^T Z / C`` (trace 1) read the query
        in the latent's own principal frame at unit scale per axis (``eps = WHITEN_EPS`` caps the
        gain at 1 / eps), so a thin direction (a blade's normal) that carries a small share of the
        latent is as visible as its long axis; still invariant, since ``M`` turns with the latent.
        The Gram part is the same for every query of a cloud, so its share of the first layer is
        computed once per cloud (identical to feeding the concatenation, 8x less work per query)."""
        c, k = self.config.latent, self._per_query
        feats = [torch.einsum("bcd,bmd->bmc", latent, queries), (queries * queries).sum(-1, keepdim=True)]
        if self.config.whitened:
            M = latent.transpose(1, 2) @ latent / c + WHITEN_EPS * torch.eye(3, dtype=latent.dtype, device=latent.device)
            feats.append(torch.einsum("bcd,bmd->bmc", latent, torch.linalg.solve(M, queries.transpose(1, 2)).transpose(1, 2)))
        gram = torch.einsum("bcd,bed->bce", latent, latent).flatten(1)
        first = self.decoder[0]
        per_cloud = gram @ first.weight[:, k:].T + first.bias  # (B, H)
        h = torch.relu(torch.cat(feats, dim=-1) @ first.weight[:, :k].T + per_cloud[:, None, :])
        out = [h]
        for layer in self.decoder[1:]:
            h = torch.relu(layer(h))
            out.append(h)
        return out

    def descriptors(self, latent: Tensor, queries: Tensor) -> Tensor:
        """The descriptor (B, M, sum(decoder widths)) of queries (B, M, 3): all hidden activations."""
        return torch.cat(self._hidden(latent, queries), dim=-1)

    def occupancy_logits(self, latent: Tensor, queries: Tensor) -> Tensor:
        """Occupancy logits (B, M) of queries (B, M, 3)."""
        return self.occupancy(self._hidden(latent, queries)[-1]).squeeze(-1)

    def decode(self, latent: Tensor, queries: Tensor) -> tuple[Tensor, Tensor]:
        """``(occupancy logits (B, M), descriptors (B, M, D))`` of queries (B, M, 3) from one pass
        of the decoder (what :meth:`occupancy_logits` and :meth:`descriptors` give apart)."""
        hidden = self._hidden(latent, queries)
        return self.occupancy(hidden[-1]).squeeze(-1), torch.cat(hidden, dim=-1)


def _check_same_shape(descriptors: Tensor, reference: Tensor) -> None:
    if descriptors.shape != reference.shape:
        raise ValueError(f"descriptors {tuple(descriptors.shape)} and reference {tuple(reference.shape)} must have the same shape")


def descriptor_gap(descriptors: Tensor, reference: Tensor) -> Tensor:
    """``(B,)`` relative L1 distance of descriptors (B, M, D) from ``reference`` ones of the same
    queries: ``mean |d - r| / mean |r|`` per cloud (0: equal; unchanged by a common rescaling of
    both, so it cannot be lowered by shrinking the descriptors)."""
    _check_same_shape(descriptors, reference)
    return (descriptors - reference).abs().mean(dim=(1, 2)) / reference.abs().mean(dim=(1, 2)).clamp_min(EPS)


def centred_descriptor_gap(descriptors: Tensor, reference: Tensor) -> Tensor:
    """``(B,)`` :func:`descriptor_gap` with the reference's spread about its mean over the queries
    as the denominator: ``mean |d - r| / mean |r - mean_queries(r)|``. Unlike the plain relative
    gap, a training term on it cannot be lowered by growing a component shared by every query
    (a common offset leaves both parts unchanged), nor by a common rescaling."""
    _check_same_shape(descriptors, reference)
    spread = (reference - reference.mean(dim=1, keepdim=True)).abs().mean(dim=(1, 2))
    return (descriptors - reference).abs().mean(dim=(1, 2)) / spread.clamp_min(EPS)


def contrastive_descriptor_gap(
    descriptors: Tensor, reference: Tensor, positions: Tensor, radius: float = 0.1, temperature: float = 0.1, count: int = 128
) -> Tensor:
    """``(B,)`` a contrastive gap (InfoNCE) of descriptors (B, M, D) from ``reference`` ones of the
    same queries, whose positions (B, M, 3) are ``positions``: for each of the first ``count``
    queries, its reference descriptor must be the nearest (mean L1) among the reference
    descriptors of every query farther than ``radius`` from it (nearer ones are left out: they
    may look alike). Distances are divided by their mean over each cloud's pairs, so a common
    rescaling of both sets cannot lower it; unlike the pointwise gaps it asks a view to tell
    *where* on the shape a query is, not only to agree with the complete cloud.

    Raises:
        ValueError: mismatched shapes, or a non-positive radius, temperature or count.
    """
    _check_same_shape(descriptors, reference)
    if positions.shape != (*descriptors.shape[:2], 3):
        raise ValueError(f"positions {tuple(positions.shape)} must be (B, M, 3) with the descriptors' B, M {tuple(descriptors.shape[:2])}")
    if not (radius > 0 and temperature > 0 and count > 0):
        raise ValueError(f"radius, temperature and count must be positive, got {radius}, {temperature}, {count}")
    d, r, p = descriptors[:, :count], reference[:, :count], positions[:, :count]
    distance = torch.cdist(d, r, p=1) / d.shape[-1]
    distance = distance / distance.mean(dim=(1, 2), keepdim=True).clamp_min(EPS)
    same = torch.eye(d.shape[1], dtype=torch.bool, device=d.device)
    candidates = (torch.cdist(p, p) > radius) | same
    logits = (-distance / temperature).masked_fill(~candidates, float("-inf"))
    return -torch.diagonal(logits.log_softmax(dim=-1), dim1=1, dim2=2).mean(dim=1)


def _layer_slices(widths: tuple[int, ...] | list[int], depth: int) -> list[slice]:
    """The slices of a descriptor of ``depth`` channels that hold each decoder layer of ``widths``."""
    if not widths or any(int(w) <= 0 for w in widths) or sum(int(w) for w in widths) != depth:
        raise ValueError(f"layer widths {list(widths)} must be positive and add up to the descriptor's {depth} channels")
    edges = [0]
    for w in widths:
        edges.append(edges[-1] + int(w))
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]


def layer_magnitudes(descriptors: Tensor, widths: tuple[int, ...] | list[int]) -> Tensor:
    """``(..., L)`` mean absolute value of each decoder layer's block (widths ``widths``, in order)
    of descriptors (..., M, D), over the queries and the layer's channels: which layers carry a
    descriptor's size (:meth:`NDFNet.descriptors` concatenates the layers)."""
    return torch.stack([descriptors[..., s].abs().mean(dim=(-2, -1)) for s in _layer_slices(widths, descriptors.shape[-1])], dim=-1)


def layer_balanced_distance(descriptors: Tensor, target: Tensor, widths: tuple[int, ...] | list[int]) -> Tensor:
    """``(P,)`` the mean over decoder layers of each layer's mean L1 distance of descriptors
    (P, M, D) from ``target`` (M, D), divided by that layer's magnitude in ``target``
    (:func:`descriptor_gap` per layer): every layer weighs the same whatever its size, where the
    plain mean L1 distance is ruled by the largest layer. Unchanged by rescaling one layer of both.

    Raises:
        ValueError: the shapes do not match, or ``widths`` do not add up to D.
    """
    if descriptors.ndim != 3 or descriptors.shape[1:] != target.shape:
        raise ValueError(f"descriptors {tuple(descriptors.shape)} must be (P, M, D) with the target's (M, D) {tuple(target.shape)}")
    reference = target.expand_as(descriptors)
    return torch.stack([descriptor_gap(descriptors[..., s], reference[..., s]) for s in _layer_slices(widths, target.shape[-1])], dim=-1).mean(dim=-1)


def latent_singular_values(latent: Tensor) -> Tensor:
    """``(B, 3)`` singular values, largest first, of each latent (B, C, 3) divided by its largest:
    the second and third say how far the latent's vectors spread off one axis (0: all on it)."""
    s = torch.linalg.svdvals(latent)
    return s / s[:, :1].clamp_min(EPS)


__all__ = ["NDFConfig", "NDFNet", "VNLeakyReLU", "VNLinear", "VNMaxPool", "centred_descriptor_gap", "contrastive_descriptor_gap", "descriptor_gap", "edge_features", "latent_singular_values", "layer_balanced_distance", "layer_magnitudes", "normalize"]
