"""From depth cameras to an object cloud, with no segmentation handed in (the real-camera path).

- :mod:`.frames`: the recorded-frames format (per camera a 16-bit depth PNG, optional RGB and
  mask images, a JSON file with intrinsics and ``world_T_camera``) and its reader/writer;
- :mod:`.fusion`: unprojection of depth images and fusion of the cameras (pure numpy);
- :mod:`.segmentation`: workspace crop, support-plane removal, clustering and the choice of the
  object cluster (:func:`scene_to_cloud`);
- :mod:`.grasp`: the whole path, frames to keypoints, task frame and pick pose.

Nothing here imports the simulator.
"""

from useek.perception.frames import CameraFrame, FramesError, Intrinsics, read_frames, write_frames
from useek.perception.fusion import fuse_frames, unproject_depth
from useek.perception.segmentation import SceneCloud, SceneSettings, scene_to_cloud

__all__ = [
    "CameraFrame", "FramesError", "Intrinsics", "SceneCloud", "SceneSettings", "fuse_frames", "read_frames", "scene_to_cloud",
    "unproject_depth", "write_frames",
]
