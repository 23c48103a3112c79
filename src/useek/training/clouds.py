"""Model inputs from annotated shapes: deterministic FPS resampling and the shared normalisation."""

from __future__ import annotations

import numpy as np
import torch

from useek.data.records import KeypointShape
from useek.geometry.normalization import normalize_unit_sphere
from useek.geometry.sampling import resample_cloud


def resampled_clouds(shapes: list[KeypointShape], n_points: int) -> np.ndarray:
    """Each shape's cloud brought to ``n_points`` by deterministic FPS, (S, n, 3) float32, in the
    shapes' own frame."""
    out = np.empty((len(shapes), n_points, 3), dtype=np.float32)
    for i, s in enumerate(shapes):
        out[i] = s.points[resample_cloud(s.points, n_points)]
    return out


def unit_sphere_batch(clouds: np.ndarray) -> np.ndarray:
    """Normalise every cloud of a stack (S, N, 3) with :func:`normalize_unit_sphere`."""
    return np.stack([normalize_unit_sphere(c)[0] for c in clouds]).astype(np.float32)


def random_rotations_torch(count: int, generator: torch.Generator) -> torch.Tensor:
    """Haar-uniform rotations (count, 3, 3) from unit quaternions drawn with ``generator``."""
    q = torch.randn(count, 4, generator=generator)
    q = q / q.norm(dim=1, keepdim=True)
    w, x, y, z = q.unbind(1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=1,
    ).view(count, 3, 3)
