"""Feasible episodes: initial and target poses where the ground-truth grasp can be executed.

An initial pose (any rotation, held by a support) is kept only when, for at least one demo grasp
and finger order, the ground-truth grasp can be executed. The ground-truth grasp is the scripted
demo grasp (:class:`useek.sim.tasks.GraspSpec`: keypoints and canonical axes) applied to the
instance's annotated keypoints in its true pose; its place pose moves the object by exactly the
motion from its initial to its target pose. No frame rule is involved, so a rule's mistakes (the
knife's flat-side sign, say) never remove an episode:

- the approach does not come from under the table (the approach axis points up by at most
  ``MAX_APPROACH_RISE``, i.e. about 15 degrees above horizontal);
- the pre-grasp pose has an IK solution that touches neither the table nor the object;
- the grasp pose has one that touches no table, the open hand touching the object at most
  lightly, and the straight approach between the two is continuous and free of the table;
- the object at the target pose clears the table by ``TARGET_CLEARANCE`` (lower, and the
  descent would press it into the table);
- the place pose and the pre-place pose above it have table-free IK solutions.

Draws are seeded and the choice reads ground truth only, never a method's output, so every
method runs the same episodes. The number of draws an episode needed is recorded, which gives
the rejection rate per task.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from useek.geometry.transforms import make_transform, pose_error
from useek.manipulation.imitation import GraspTransfer, approach_pose
from useek.sim.tasks import GraspSpec, demo_gripper_pose

#: Largest upward component of the approach axis: a hand approaching from below is refused.
MAX_APPROACH_RISE = 0.26
HALF_TURN_Z = make_transform(np.diag([-1.0, -1.0, 1.0]))
#: Least height (m) of the object's lowest point above the table at the target pose.
TARGET_CLEARANCE = 0.005




@dataclass(frozen=True)
class EpisodePoses:
    """The poses an episode runs: the instance's initial pose, the target pose, how many draws
    it took, and which ground-truth grasp made it feasible (None with ``--all-poses``)."""

    initial: np.ndarray
    target: np.ndarray
    draws: int
    feasible_grasp: str | None


class InfeasibleEpisode(RuntimeError):
    """No draw within the budget was feasible for the ground-truth grasp."""


def ground_truth_picks(grasps: Sequence[GraspSpec], keypoints: dict[int, np.ndarray], rotation: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """``(name, pick pose)`` of every scripted demo grasp and its half-turn twin on an object
    whose world keypoints are ``keypoints`` and whose rotation is ``rotation``."""
    out = []
    for g in grasps:
        pick = demo_gripper_pose(g, keypoints, rotation)
        out += [(g.name, pick), (f"{g.name} (half turn)", pick @ HALF_TURN_Z)]
    return out


def grasp_offset(pick: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """``(metres, radians)`` between two gripper poses (4x4): the distance of their origins and the
    rotation angle between them, the smaller over ``reference`` and its half-turn twin (the
    parallel gripper is the same after a half turn about its approach axis)."""
    pick, reference = np.asarray(pick, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    if pick.shape != (4, 4) or reference.shape != (4, 4):
        raise ValueError(f"grasp_offset: expected two 4x4 poses, got {pick.shape} and {reference.shape}")
    return min((pose_error(pick, r) for r in (reference, reference @ HALF_TURN_Z)), key=lambda error: error[1])


def grasp_is_executable(panda, table: int, body: int, pick: np.ndarray, approach_distance: float) -> bool:
    """The checks of the module docstring for the grasp half: approach side, pre-grasp and grasp
    IK free of collisions, and a continuous straight approach."""
    from useek.sim.panda import IKError

    if pick[2, 2] > MAX_APPROACH_RISE:
        return False
    try:
        q_pre = panda.inverse(approach_pose(pick, approach_distance), is_free=panda.collision_checker([table, body]))
        panda.cartesian_path(q_pre, pick, is_free=panda.collision_checker([table], touching=[body]))
    except IKError:
        return False
    return True


def place_is_executable(panda, table: int, place: np.ndarray, clearance: float) -> bool:
    """Table-free IK solutions for the place pose and the pre-place pose ``clearance`` above it."""
    from useek.sim.panda import IKError

    free = panda.collision_checker([table])
    pre_place = make_transform(place[:3, :3], place[:3, 3] + [0.0, 0.0, clearance])
    try:
        q = panda.inverse(pre_place, is_free=free)
        panda.inverse(place, seed_q=q, is_free=free)
    except IKError:
        return False
    return True


def sample_feasible_poses(
    scene,
    panda,
    grasps: Sequence[GraspSpec],
    draw_initial: Callable[[np.random.Generator], np.ndarray],
    draw_target: Callable[[np.random.Generator], np.ndarray],
    add_instance: Callable[[np.ndarray], object],
    rng: np.random.Generator,
    approach_distance: float,
    place_clearance: float,
    max_draws: int = 50,
    check: bool = True,
    target_clearance: Callable[[np.ndarray], float] | None = None,
) -> EpisodePoses:
    """Draw (initial pose, target pose) pairs until one is feasible (see the module docstring).

    ``draw_initial(rng)`` / ``draw_target(rng)`` give 4x4 poses; ``add_instance(pose)`` puts the
    instance in the scene (held by a support) and returns its ``SimObject``, which is removed
    again. ``target_clearance(pose)`` (optional) gives the height of the object's lowest point
    above the table at a target pose. With ``check=False`` the first draw is returned unchecked
    (``--all-poses``).

    Raises:
        InfeasibleEpisode: no feasible draw within ``max_draws``.
    """
    for draw in range(1, max_draws + 1):
        initial, target = draw_initial(rng), draw_target(rng)
        if not check:
            return EpisodePoses(initial, target, draw, None)
        if target_clearance is not None and target_clearance(target) < TARGET_CLEARANCE:
            continue
        obj = add_instance(initial)
        try:
            keypoints = obj.world_keypoints(scene.client)
            for name, pick in ground_truth_picks(grasps, keypoints, initial[:3, :3]):
                if not grasp_is_executable(panda, scene.table, obj.body, pick, approach_distance):
                    continue
                place = GraspTransfer.place(target, initial, pick)
                if place_is_executable(panda, scene.table, place, place_clearance):
                    return EpisodePoses(initial, target, draw, name)
        finally:
            scene.release(obj)
            scene.client.removeBody(obj.body)
    raise InfeasibleEpisode(f"no feasible initial and target pose in {max_draws} draws")


__all__ = [
    "EpisodePoses", "InfeasibleEpisode", "MAX_APPROACH_RISE", "TARGET_CLEARANCE", "ground_truth_picks", "grasp_is_executable", "grasp_offset",
    "place_is_executable", "sample_feasible_poses",
]
