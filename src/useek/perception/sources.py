"""Where a scene's frames come from: one entry point for every source, so that nothing
downstream (fusion, segmentation, grasp, place) knows which it was.

- a frames folder (:mod:`useek.perception.frames`);
- a ROS 2 bag, MCAP or sqlite3 (:mod:`useek.perception.ros2_bag`), with a
  :class:`~useek.perception.ros2_bag.BagSelection` of topics and time.
"""

from __future__ import annotations

from pathlib import Path

from useek.perception.frames import CameraFrame, FramesError, read_frames
from useek.perception.ros2_bag import BagSelection, is_ros2_bag, read_ros2_bag


def read_scene(source: str | Path, bag: BagSelection | None = None) -> list[CameraFrame]:
    """The cameras of ``source``: a ROS 2 bag (folder with ``metadata.yaml``, or its ``.mcap`` /
    ``.db3`` file) read with ``bag``, else a frames folder.

    Raises:
        FramesError: no such source, or one that cannot be read (the message names it).
    """
    path = Path(source)
    if is_ros2_bag(path):
        return read_ros2_bag(path, bag)
    if path.suffix == ".bag":
        raise FramesError(f"{path}: RealSense .bag files are not read yet: record a ROS 2 bag (MCAP), or a frames folder")
    if bag is not None and bag != BagSelection():
        raise FramesError(f"{path}: topics, a stamp or a bag depth scale were given, but this is not a ROS 2 bag")
    return read_frames(path)


__all__ = ["read_scene"]
