"""Keypoint task frames and one-shot imitation: pure pose algebra, no simulator imports."""

from useek.manipulation.frames import FrameError, FrameRule, fit_origin, frame_rule, task_frame
from useek.manipulation.imitation import Demo, KeypointSource, OneShotImitation, approach_pose

__all__ = ["Demo", "FrameError", "FrameRule", "KeypointSource", "OneShotImitation", "approach_pose", "fit_origin", "frame_rule", "task_frame"]
