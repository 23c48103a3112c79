"""The student: an exactly SE(3)-invariant point network in the spirit of SPRIN, lean enough for CPU.

``InvariantNet(points (B, N, 3)) -> logits (B, N, K)``; ``encode`` gives the per-point features
(B, N, C) and a global feature (B, G) for heads built on the encoder (e.g. "Skeleton Merger with
an invariant encoder"). Configs: :class:`InvariantNetConfig` (CPU default, 2048 -> 256 -> 64),
``.fast()`` (2048 -> 128 -> 32, ~30% faster), ``InvariantNetConfig.original_size()`` (about the
original SPRIN student: ~29 M parameters, ~10 GFLOP per 2048-point cloud, for a GPU) and
``.tiny()`` (tests).

Why the output is invariant
---------------------------
The network never sees a coordinate. Each cloud is centred on its centroid and divided by its
largest point norm (the project's unit-sphere frame), which removes translation and scale and
leaves a cloud known up to a rotation about the origin. Everything the layers consume is a
function of distances, angles and signed volumes:

* neighbour structure (FPS centres, k nearest neighbours, nearest centres for interpolation) is
  chosen from pairwise distances, so the index sets are the same for a cloud in any pose (up to
  exact distance ties; ties between coincident points are harmless, as those points carry
  identical features);
* per (query ``s``, neighbour ``r``), with ``m`` the mean of the neighbours of ``s`` and ``o`` the
  origin, the kernel input holds SPRIN's 8 scalars (cos of the angle s-o-r, ``|r|``,
  ``|m - r|``, ``|r - s|``, ``|s - m|``, the three cosines of the triangle (s, r, m)) plus ``|s|``,
  ``|m|``, cos(r - s, s) and cos(m - s, s) (12; the local lengths divided by a neighbourhood
  scale). ``|s|, |r|, |m|, |r-s|, |s-m|, |m-r|`` are the six edges of the tetrahedron
  (o, s, r, m), which fixes it up to a rotation *or a reflection*. (Besides, a Linear layer on
  12 inputs trains several times faster on MKL than on 8-11: its weight-gradient GEMM is slow
  for narrow odd widths.)
* ``chiral=True`` (default) adds the normalised signed volume ``det[s, r-s, m-s] / (|s||r-s||m-s|)``,
  a pseudo-scalar: unchanged by rotations, negated by reflections. Without it the network is
  O(3)-invariant, like SPRIN, and cannot tell a left wingtip from a right one on a
  mirror-symmetric shape; teacher labels are consistently handed, so the student should be too;
* the signed volume vanishes where ``s, r, m`` are coplanar with the origin, e.g. in an all-point
  convolution, whose neighbourhood mean is the centroid. Convolutions can therefore have learned
  *anchors* (``InvariantConvConfig.anchors``): points ``a_j = sum_i softmax_i(w_j . f_i) x_i``
  (attention-weighted means with invariant weights, so they move with the cloud) adding
  cos(s, a_j), cos(r, a_j) and det[s, r, a_j] per pair. The default uses two in its all-point
  convolution on the coarsest level: on procedural airplanes they took the wingtip channels from
  chance level (argmax on the wrong wingtip half of the time) to mostly right;
* interpolation weights (inverse distances), layer norms and max/mean pooling are invariant too.

Numerical choices
-----------------
* Geometry (normalisation, FPS, distances, pair scalars) runs in float64 (``geometry_dtype``), the
  layers in the parameters' dtype. With a float64 model and input the output is invariant to
  ~1e-12. Float32 input carries its own rounding (a rotated float32 cloud is a slightly
  different cloud, ~1e-7 relative), which moves float32 logits by ~1e-5 at most (measured over
  72 clouds x 20 poses: median 3e-6, max 1.1e-5).
* Near-ties: two candidate neighbours equidistant to ~1e-7 can swap under that rounding. Hard
  k-NN then moves the output by one neighbour's share (1e-2 measured), so neighbourhoods are
  tapered: a k-NN convolution weights neighbour ``j`` by ``clip((D - d_j) / (taper D), 0, 1)``,
  ``D`` the distance to the first point left out (``taper`` = 0.25; the mean ``m`` uses the
  same weights), and interpolation weights the 3 nearest coarse points by ``taper_weight / d``
  against the 4th. A swap at the edge then involves two weights of ~0. FPS choices are not
  tapered (near-ties there were not observed); exactly symmetric inputs such as lattices have
  exact FPS ties, which no pose-independent rule can break.
* Softened norms ``sqrt(|v|^2 + e^2)`` everywhere in the pair scalars: a cosine of a vector much
  shorter than ``e`` goes to 0 continuously instead of amplifying rounding noise (the
  neighbourhood mean ``m`` can come arbitrarily close to ``s``). ``e`` = ``eps`` = 1e-3 for
  vectors from the centroid, ``local_eps`` = 0.05 of the neighbourhood scale for local ones.
  With it, degenerate inputs are safe in the forward and the backward pass: a point at the
  centroid, ``r == s``, duplicated points, ``m == s``, an all-identical or collinear cloud and
  ``N`` below any ``k`` or centre count (clamped to what exists) give finite values and
  gradients (also with respect to the points).
* Dot products come from squared edge lengths (law of cosines), exact enough in float64, and
  ``r == s`` gives exactly zero. Local lengths are divided by ``sqrt(k / N_source)``, about the
  k-NN radius of ``N_source`` points on a surface in the unit sphere, so kernel inputs are O(1).

Architecture
------------
A U-Net over FPS levels (default ``N -> 256 -> 64``). Features come from low-rank continuous
convolutions (SPRIN's sparse SO(3) convolution): for query ``s`` with neighbours ``r``,
``out_s = ReLU(LN(W vec(sum_r w_r kernel(g_sr) (outer) f_r)))`` where ``kernel`` is a small MLP
from the pair scalars ``g_sr`` to ``rank`` weights and ``w_r`` the normalised tapered neighbour
weights (1/k for an all-point convolution); optionally ``glob`` extra channels, the max
over the level of a linear map of the output (SPRIN's global information propagation). A level
has a "down" convolution (its centres gathering the previous level's points and features) and
in-level convolutions (``neighbors=0``: all points of the level). The decoder goes back up level
by level: 3-NN inverse-distance interpolation of the coarse features, the finer level's skip
features and, optionally, an "up" convolution (each fine point convolving its nearest coarse
centres: a learned, geometry-aware interpolation) are concatenated and mixed by a unit MLP
(Linear + LayerNorm + ReLU), then in-level convolutions. A per-point MLP head gives K logits.
Input point features are the invariant scalars ``[1, |p|]``; the first kernel sees the geometry.

Normalisation is LayerNorm over channels, per point: nothing depends on the batch, so a batch of
one trains, a batched forward equals per-cloud forwards, and DDP gradients equal single-process
ones. Deterministic: no dropout, no random neighbour subsets (SPRIN draws a random half of the 64
nearest; here the k nearest), FPS starts at the point farthest from the centroid.

Cost on CPU
-----------
The CPU default avoids any N x N neighbour search: input points only meet the 256 level-1
centres (the FPS distance rows are the reference distances of the level-1 k-NN; each input
point's 4 nearest centres serve both the interpolation and the 3-neighbour up convolution, with
the 4th as the taper's edge). FPS (:func:`useek.geometry.sampling.farthest_point_sampling_rows`)
runs in numpy on CPU (a torch loop pays several microseconds per operation, ~10x the
arithmetic) and in torch elsewhere. The k nearest come from
:func:`useek.geometry.neighbors.knn_indices` and, for each point's nearest centres,
:func:`~useek.geometry.neighbors.knn_to_centres`: on CPU a KD-tree per cloud (and the centres'
own lists) instead of ``torch.topk`` over distance matrices, which cost more than the rest of
the index building together; both return exactly the top-k's lists (near-ties go to the
top-k itself). See ``benchmarks/student_network_speed.py`` for measured numbers.

Neighbour structure comes from :meth:`InvariantNet.compute_indices` as an
:class:`InvariantIndices` (:mod:`.indices`). It depends only on the shape of a cloud, so a
data loader can compute it once per shape (``B = 1``), :meth:`InvariantIndices.cat` it into batches and pass it to
``forward`` for any pose of that shape.

Train and run the network at the same number of points: centre counts are absolute, so a
1024-point cloud puts twice as many input points in each level-1 neighbourhood as a 2048-point one.

Modules: :mod:`.config` (the dataclasses), :mod:`.geometry` (normalisation, pair scalars,
weights), :mod:`.indices` (neighbour structure), :mod:`.layers` (convolution, interpolation)
and :mod:`.net` (:class:`InvariantNet` and :class:`ForwardGeometry`, the geometry of one forward
pass, which the network's layers share).
"""

from useek.geometry.sampling import _fps_torch, farthest_point_sampling_rows  # noqa: F401 (tests use _fps_torch)
from useek.models.invariant.config import (
    INTERP_NEIGHBORS,
    InvariantConvConfig,
    InvariantLevelConfig,
    InvariantNetConfig,
    InvariantUpConfig,
)
from useek.models.invariant.geometry import NEIGHBOR_WEIGHT_FLOOR, neighbor_weights, normalize_clouds, pair_invariants
from useek.models.invariant.indices import InvariantIndices, compute_invariant_indices
from useek.models.invariant.layers import InvariantConv
from useek.models.invariant.net import ForwardGeometry, InvariantNet, Neighbourhood

__all__ = [
    "INTERP_NEIGHBORS",
    "NEIGHBOR_WEIGHT_FLOOR",
    "ForwardGeometry",
    "InvariantConv",
    "InvariantConvConfig",
    "InvariantIndices",
    "InvariantLevelConfig",
    "InvariantNet",
    "InvariantNetConfig",
    "InvariantUpConfig",
    "Neighbourhood",
    "compute_invariant_indices",
    "farthest_point_sampling_rows",
    "neighbor_weights",
    "normalize_clouds",
    "pair_invariants",
]
