"""Closed-loop placing: the place pose corrected from what is seen of the object in the hand.

An open-loop place assumes the object sits in the hand as it was grasped:
``place = target_frame @ inv(frame) @ executed_pick``. Once the object is held, the robot can look
at it again. With ``frame_now`` (the object's frame found on the in-hand cloud) and ``hand_now``
(the hand's pose, from the joint state), both in the world, the hand pose that brings the object's
frame onto the target frame is::

    place = target_frame @ inv(frame_now) @ hand_now

which is the open-loop formula with the grasp replaced by the observed relation. What is kept
between looks is ``hand_T_frame = inv(hand) @ frame``: where the object's frame sits in the hand.
Each look compares the relation the current place assumes with the one it sees, and corrects the
place only when they differ by more than a tolerance (a look whose view is worse than the last one
then leaves a good place alone). Pure pose algebra: frames come from any method's perception.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from useek.geometry.transforms import invert_transform, pose_error
from useek.geometry.validation import as_transform
from useek.manipulation.imitation import GraspTransfer


def hand_T_frame(frame: np.ndarray, hand: np.ndarray) -> np.ndarray:
    """Where an object frame (world) sits in the hand (world): ``inv(hand) @ frame``."""
    return invert_transform(as_transform(hand, name="hand pose")) @ as_transform(frame, name="object frame")


def corrected_place(target_frame: np.ndarray, frame_now: np.ndarray, hand_now: np.ndarray) -> np.ndarray:
    """The hand pose that moves the held object, whose frame is ``frame_now`` while the hand is
    at ``hand_now``, so that its frame becomes ``target_frame`` (all world poses).

    Example: the object slipped 2 cm along the fingers; the corrected place puts it on target.
        >>> import numpy as np
        >>> from useek.geometry import make_transform
        >>> hand_now = make_transform(translation=[0.5, 0.0, 0.4])
        >>> frame_now = make_transform(translation=[0.52, 0.0, 0.4])     # seen in the hand
        >>> target = make_transform(translation=[0.3, 0.3, 0.1])
        >>> place = corrected_place(target, frame_now, hand_now)
        >>> place[:3, 3].round(3)
        array([0.28, 0.3 , 0.1 ])
        >>> np.allclose(place @ hand_T_frame(frame_now, hand_now), target)  # the object's frame lands on the target
        True
    """
    return GraspTransfer.place(target_frame, frame_now, hand_now)


@dataclass(frozen=True)
class InHandRelation:
    """The object frame's pose in the hand that a place pose assumes, and where it came from
    (``"grasp"``: the commanded grasp, or the name of the look that measured it)."""

    hand_T_frame: np.ndarray
    source: str = "grasp"

    @classmethod
    def at_grasp(cls, frame: np.ndarray, pick: np.ndarray) -> InHandRelation:
        """The open-loop assumption: the object frame seen before the grasp, in the commanded pick."""
        return cls(hand_T_frame(frame, pick), "grasp")

    def place(self, target_frame: np.ndarray, hand: np.ndarray) -> np.ndarray:
        """The place pose under this relation (``hand`` is any hand pose; the result does not
        depend on it)."""
        return corrected_place(target_frame, as_transform(hand) @ self.hand_T_frame, hand)


@dataclass(frozen=True)
class LookOutcome:
    """One look at the held object: how far its observed relation is from the assumed one
    (metres, radians), and the relation the place assumes from now on."""

    moved_m: float
    moved_rad: float
    corrected: bool
    relation: InHandRelation
    implausible: bool = False


def look_again(
    assumed: InHandRelation, frame_now: np.ndarray, hand_now: np.ndarray, name: str, tolerance_m: float, tolerance_rad: float,
    grasped: InHandRelation | None = None, max_slip_m: float = np.inf, max_slip_rad: float = np.inf,
) -> LookOutcome:
    """Compare the relation observed by the look ``name`` (object frame ``frame_now`` with the
    hand at ``hand_now``) with ``assumed``; the observed relation replaces it when the two
    differ by more than ``tolerance_m`` or ``tolerance_rad`` (both 0: always), unless it is
    farther than ``max_slip_m`` or ``max_slip_rad`` from ``grasped`` (the relation at the grasp):
    a slip the fingers could not have let happen is a perception error (``implausible``)."""
    seen = hand_T_frame(frame_now, hand_now)
    moved_m, moved_rad = pose_error(seen, assumed.hand_T_frame)
    corrected = moved_m > tolerance_m or moved_rad > tolerance_rad
    if corrected and grasped is not None:
        slip_m, slip_rad = pose_error(seen, grasped.hand_T_frame)
        if slip_m > max_slip_m or slip_rad > max_slip_rad:
            return LookOutcome(moved_m, moved_rad, False, assumed, implausible=True)
    return LookOutcome(moved_m, moved_rad, corrected, InHandRelation(seen, name) if corrected else assumed)


__all__ = ["InHandRelation", "LookOutcome", "corrected_place", "hand_T_frame", "look_again"]
