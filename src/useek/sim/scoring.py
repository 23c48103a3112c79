"""Scoring an episode from ground truth only: the object's frame (its annotated keypoints and
surface, through the category's frame rule) against the target's, within the task's tolerances."""

from __future__ import annotations

import numpy as np

from useek.geometry.transforms import rotation_angle
from useek.manipulation.frames import frame_rule, task_frame
from useek.sim.tasks import TaskSpec, rotation_errors

#: The origin fraction of ground-truth frames whose rule puts the origin at the grasp.
EVAL_ORIGIN_FRACTION = 0.5


def ground_truth_frame(keypoints: dict[int, np.ndarray], surface: np.ndarray, category: str) -> np.ndarray:
    """The task frame from ground truth: annotated keypoints and mesh surface samples."""
    return task_frame(frame_rule(category), keypoints, surface, EVAL_ORIGIN_FRACTION)


def symmetric_frame(achieved: np.ndarray, wanted: np.ndarray, axis: str) -> np.ndarray:
    """``achieved`` turned about its own ``axis`` (x, y or z) to lie nearest ``wanted`` (the
    object is the same after such a turn: a cup about its up axis)."""
    from useek.geometry.transforms import axis_angle_to_matrix, make_transform

    unit = np.eye(3)[{"x": 0, "y": 1, "z": 2}[axis]]
    turns = [make_transform(axis_angle_to_matrix(unit, a)) for a in np.linspace(-np.pi, np.pi, 721)]
    return min((achieved @ t for t in turns), key=lambda f: rotation_angle(wanted[:3, :3].T @ f[:3, :3]))


def score_at_place_pose(
    finger_contacts: int, keypoints, surface: np.ndarray, target, task: TaskSpec, category: str, result, symmetry: str | None = None
) -> None:
    """The episode's outcome once the hand is at the place pose: "dropped on the way" when no
    finger touches the object any more (wherever it lies, it is not scored), else
    :func:`score_placement` of its ground-truth ``keypoints`` and ``surface`` against ``target``."""
    if finger_contacts == 0:
        result.overall_success = False
        result.failure = "dropped on the way"
        return
    score_placement(keypoints, surface, target, task, category, result, symmetry)


def score_placement(keypoints, surface: np.ndarray, target, task: TaskSpec, category: str, result, symmetry: str | None = None) -> None:
    """Overall success: the object's ground-truth frame (from its keypoints and surface) within
    the task's tolerances of the target's (``target`` = its keypoints and surface); for an object
    with a ``symmetry`` axis, up to a turn about it (:func:`symmetric_frame`)."""
    achieved = ground_truth_frame(keypoints, surface, category)
    wanted = ground_truth_frame(*target, category)
    if symmetry is not None:
        achieved = symmetric_frame(achieved, wanted, symmetry)
    result.pos_err_m = float(np.linalg.norm(achieved[:3, 3] - wanted[:3, 3]))
    errs = rotation_errors(achieved, wanted)
    result.rot_err_rad = float(rotation_angle(wanted[:3, :3].T @ achieved[:3, :3]))
    result.overall_success = bool(result.pos_err_m <= task.position_tolerance and (errs <= task.angle_tolerance).all())
    result.failure = None if result.overall_success else f"placed off target ({result.pos_err_m:.3f} m, {np.round(errs, 3).tolist()} rad)"


__all__ = ["EVAL_ORIGIN_FRACTION", "ground_truth_frame", "score_at_place_pose", "score_placement", "symmetric_frame"]
