"""Keypoint task frames and one-shot imitation: pure pose algebra, no simulator imports."""

from useek.manipulation.frames import FrameError, FrameRule, fit_origin, frame_rule, task_frame
from useek.manipulation.imitation import Demo, GraspTransfer, KeypointSource, OneShotImitation, approach_pose

__all__ = ["Demo", "FrameError", "GraspTransfer", "FrameRule", "KeypointSource", "OneShotImitation", "approach_pose", "fit_origin", "frame_rule", "task_frame"]
