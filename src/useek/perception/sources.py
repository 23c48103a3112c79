"""Where a scene's frames come from: one entry point for every source, so that nothing
downstream (fusion, segmentation, grasp, place) knows which it was.

- a frames folder (:mod:`useek.perception.frames`);
- a ROS 2 bag, MCAP or sqlite3 (:mod:`useek.perception.ros2_bag`), with a
  :class:`~useek.perception.ros2_bag.BagSelection` of topics and time;
- a RealSense rig (:mod:`useek.perception.realsense`): its calibration file, with each camera's
  recording, or live devices by serial number.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from useek.perception.frames import CameraFrame, FramesError, read_frames
from useek.perception.realsense import RECORDING_SUFFIXES, capture_live, is_realsense_rig, read_rig
from useek.perception.ros2_bag import BagSelection, is_ros2_bag, read_ros2_bag


def read_scene(source: str | Path, bag: BagSelection | None = None, live: Sequence[str] | None = None) -> list[CameraFrame]:
    """The cameras of ``source``: with ``live`` (serial numbers), one frame of each live
    RealSense device, posed by ``source``, the rig's calibration file; else a RealSense rig's
    calibration file (each camera's recording), a ROS 2 bag (folder with ``metadata.yaml``, or
    its ``.mcap`` / ``.db3`` file) read with ``bag``, or a frames folder.

    Raises:
        FramesError: no such source, or one that cannot be read (the message names it).
    """
    path = Path(source)
    if live:
        return capture_live(list(live), path)
    if is_realsense_rig(path):
        return read_rig(path)
    if path.is_file() and path.suffix in RECORDING_SUFFIXES and not (path.parent / "metadata.yaml").is_file():
        raise FramesError(f"{path}: a RealSense recording of one camera: give its rig's calibration file (cameras with world_T_camera and recording)")
    if is_ros2_bag(path):
        return read_ros2_bag(path, bag)
    if bag is not None and bag != BagSelection():
        raise FramesError(f"{path}: topics, a stamp or a bag depth scale were given, but this is not a ROS 2 bag")
    return read_frames(path)


__all__ = ["read_scene"]
