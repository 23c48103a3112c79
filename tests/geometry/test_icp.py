"""Trimmed ICP recovers a small motion between two partial views of one shape."""

import numpy as np
import pytest
import trimesh

from useek.geometry.icp import trimmed_icp
from useek.geometry.transforms import axis_angle_to_matrix, make_transform, pose_error


def test_trimmed_icp_recovers_a_slip_between_partial_views():
    mesh = trimesh.creation.box([0.2, 0.05, 0.03])
    mesh = trimesh.util.concatenate([mesh, trimesh.creation.box([0.04, 0.12, 0.03], make_transform(None, [0.06, 0.05, 0.0]))])  # an L: no symmetry
    P = np.asarray(trimesh.sample.sample_surface(mesh, 4000, seed=0)[0])
    slip = make_transform(axis_angle_to_matrix(np.array([0.3, 1.0, 0.2]), 0.15), [0.01, -0.008, 0.005])
    source = P[P[:, 2] > -0.005]  # one view sees the top, the other the side: they overlap in part
    target = (P @ slip[:3, :3].T + slip[:3, 3])[P[:, 1] < 0.06]
    fit = trimmed_icp(source, target)
    assert pose_error(fit.transform, slip)[0] < 2e-3 and pose_error(fit.transform, slip)[1] < 0.02
    assert 0.3 < fit.overlap <= 1.0 and fit.median_distance < 3e-3
    with pytest.raises(ValueError, match="at least 3 finite points"):
        trimmed_icp(source[:2], target)
