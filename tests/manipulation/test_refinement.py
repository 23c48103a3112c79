"""Grasp re-centring: a transferred grasp off a bar's centre is moved back to the demo's offset."""

import numpy as np
import pytest

from useek.geometry.transforms import axis_angle_to_matrix, make_transform, random_transform
from useek.manipulation.refinement import CentringSettings, closing_offset, recentred_grasp


def _bar(width: float, rng) -> np.ndarray:
    """Points of a bar along x, ``width`` wide along y and 2 cm deep along z, centred at the origin."""
    return rng.uniform([-0.1, -width / 2, -0.01], [0.1, width / 2, 0.01], size=(3000, 3))


@pytest.mark.parametrize("seed", range(3))
def test_a_grasp_off_the_bar_returns_to_the_demos_offset(seed):
    rng = np.random.default_rng(seed)
    world = random_transform(rng)
    bar = _bar(0.045, rng) @ world[:3, :3].T + world[:3, 3]
    demo = world @ make_transform(None, [0.0, 0.003, 0.0])  # the demo grasps 3 mm off the middle
    demo_offset = closing_offset(bar, demo)
    assert demo_offset == pytest.approx(0.003, abs=1e-3)
    turn = make_transform(axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), 0.05))
    off = world @ make_transform(None, [0.01, 0.018, 0.002]) @ turn  # transferred 1.8 cm along the closing axis
    fixed, shift = recentred_grasp(off, bar, demo_offset)
    assert shift == pytest.approx(0.015, abs=2e-3)
    assert closing_offset(bar, fixed) == pytest.approx(demo_offset, abs=2e-3)
    np.testing.assert_allclose(fixed[:3, :3], off[:3, :3])  # only shifted, along its own y
    far, capped = recentred_grasp(world @ make_transform(None, [0.0, 0.045, 0.0]), bar, demo_offset, CentringSettings(max_shift=0.02))
    assert abs(capped) == pytest.approx(0.02)


def test_nothing_between_the_fingers_leaves_the_grasp():
    rng = np.random.default_rng(0)
    bar = _bar(0.04, rng) + [0.0, 0.0, 0.5]  # far from the grasp
    grasp = np.eye(4)
    assert closing_offset(bar, grasp) is None
    same, shift = recentred_grasp(grasp, bar, 0.0)
    assert shift == 0.0 and np.array_equal(same, grasp)
    with pytest.raises(ValueError, match="centring settings"):
        CentringSettings(half_width=0.0)
