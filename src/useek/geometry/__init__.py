"""Pure geometry: rotations and SE(3), normalisation, sampling, neighbours, NMS."""

from useek.geometry.neighbors import knn, nearest_distance, radius_neighbors
from useek.geometry.nms import greedy_channel_nms, point_nms
from useek.geometry.normalization import Normalization, normalize_bounding_box, normalize_unit_sphere
from useek.geometry.sampling import farthest_point_sampling, farthest_point_sampling_torch, resample_cloud
from useek.geometry.transforms import (
    apply_transform,
    axis_angle_to_matrix,
    invert_transform,
    make_transform,
    random_rotation,
    random_rotations,
    random_transform,
    rigid_fit,
    robust_rigid_fit,
    rotation_angle,
    transform_frames,
)
from useek.geometry.validation import as_cloud, as_transform

__all__ = [
    "Normalization",
    "apply_transform",
    "as_cloud",
    "as_transform",
    "axis_angle_to_matrix",
    "farthest_point_sampling",
    "farthest_point_sampling_torch",
    "greedy_channel_nms",
    "invert_transform",
    "knn",
    "make_transform",
    "nearest_distance",
    "normalize_bounding_box",
    "normalize_unit_sphere",
    "point_nms",
    "radius_neighbors",
    "random_rotation",
    "random_rotations",
    "random_transform",
    "resample_cloud",
    "rigid_fit",
    "robust_rigid_fit",
    "rotation_angle",
    "transform_frames",
]
