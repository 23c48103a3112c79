"""Partial views of a shape at rest ("table" views): the rest poses of a mesh, the ring of
cameras about a rest pose's up axis, and the side the shape rests on missing from the view."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from useek.training.views import RING_ELEVATION, render_partial_view, rest_up_directions, view_directions_of


def _slab() -> trimesh.Trimesh:
    """A 1 x 2 x 0.2 box: it rests on one of its two large faces far more often than on an edge face."""
    return trimesh.creation.box(extents=(1.0, 2.0, 0.2))


def test_a_slab_rests_on_its_large_faces():
    ups, probabilities = rest_up_directions(_slab().vertices, _slab().faces)
    assert np.allclose(np.linalg.norm(ups, axis=1), 1.0) and probabilities.sum() == pytest.approx(1.0)
    assert np.all(np.diff(probabilities) <= 1e-12)  # most probable first
    assert np.allclose(np.abs(ups[:2]), [0.0, 0.0, 1.0], atol=1e-6)  # +z and -z: the two large faces
    assert probabilities[:2].sum() > 0.6


def test_table_cameras_ring_the_rest_pose_up_axis():
    rest = rest_up_directions(_slab().vertices, _slab().faces)
    rng = np.random.default_rng(0)
    for _ in range(10):
        d = view_directions_of("table", rng, rest)
        assert d.shape == (4, 3) and np.allclose(np.linalg.norm(d, axis=1), 1.0)
        # some rest pose's up axis sees all four cameras at one elevation, within the ring's range
        elevations = np.arcsin(np.clip(d @ rest[0].T, -1.0, 1.0)).T  # (rest poses, cameras)
        ringed = np.ptp(elevations, axis=1) < 1e-9
        within = np.all((elevations >= RING_ELEVATION[0] - 1e-9) & (elevations <= RING_ELEVATION[1] + 1e-9), axis=1)
        assert np.any(ringed & within)
    with pytest.raises(ValueError, match="rest poses"):
        view_directions_of("table", rng)
    with pytest.raises(ValueError, match="view kind"):
        view_directions_of("bogus", rng)


def test_a_table_view_misses_the_face_the_slab_rests_on():
    mesh = _slab()
    rng = np.random.default_rng(1)
    for _ in range(4):
        cloud = render_partial_view(mesh.vertices, mesh.faces, "table", 256, rng)
        inner = (np.abs(cloud[:, 0]) < 0.45) & (np.abs(cloud[:, 1]) < 0.95)  # off the side faces' edges
        top, bottom = int((inner & (cloud[:, 2] > 0.099)).sum()), int((inner & (cloud[:, 2] < -0.099)).sum())
        assert max(top, bottom) > 100 and min(top, bottom) == 0  # one large face seen, the other not


def test_a_degenerate_mesh_has_no_rest_pose():
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=[[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match="no stable rest pose"):
        rest_up_directions(flat.vertices, flat.faces)
