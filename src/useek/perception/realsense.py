"""Intel RealSense cameras: recordings (librealsense's own files) and live devices, as frames.

A rig is a calibration file (JSON) naming each camera and its pose in the world::

    {"world_frame": "world",
     "cameras": {"cam0": {"serial": "123456789012", "world_T_camera": [[4 x 4]], "recording": "cam0.db3"},
                 "cam1": {...}}}

- ``world_T_camera``: the depth camera's pose (rigid; OpenCV axes, as every frame here), from
  your extrinsic calibration;
- ``recording`` (optional): the camera's recording, relative to the calibration file, as
  librealsense writes it (``rs.recorder``; a ``.db3`` file since librealsense 2.56, ``.bag``
  before): the first depth frame is read, with its intrinsics and depth units;
- ``serial`` (optional): the device's serial number, for :func:`capture_live`.

Depth is read as recorded (``z16`` units of the device's depth scale). ``pip install pyrealsense2``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from useek.perception.frames import CameraFrame, FramesError, Intrinsics, check_rigid, depth_units

#: Recording suffixes librealsense writes (2.56+: rosbag2 sqlite3; before: ROS 1 bags).
RECORDING_SUFFIXES = (".db3", ".bag")


def _rs():
    try:
        import pyrealsense2 as rs
    except ImportError:
        raise FramesError("RealSense input needs pyrealsense2: pip install pyrealsense2") from None
    return rs


def read_calibration(path: str | Path) -> dict[str, dict[str, Any]]:
    """The cameras of a rig's calibration file (see the module docstring), by name, each with its
    ``world_T_camera`` checked rigid and its ``recording`` made absolute.

    Raises:
        FramesError: unreadable JSON, or a camera without a rigid ``world_T_camera``.
    """
    from useek.io import read_json

    path = Path(path)
    try:
        meta = read_json(path, expect=dict)
    except ValueError as exc:
        raise FramesError(str(exc)) from None
    cameras = meta.get("cameras")
    if not isinstance(cameras, dict) or not cameras:
        raise FramesError(f"{path}: cameras: expected a mapping of camera names to their calibration")
    out = {}
    for name, cam in cameras.items():
        if not isinstance(cam, dict) or "world_T_camera" not in cam:
            raise FramesError(f"{path}: cameras.{name}: needs world_T_camera (a rigid 4x4)")
        entry = {"world_T_camera": check_rigid(cam["world_T_camera"], f"{path}: cameras.{name}.world_T_camera")}
        if "recording" in cam:
            entry["recording"] = path.parent / str(cam["recording"])
        if "serial" in cam:
            entry["serial"] = str(cam["serial"])
        out[str(name)] = entry
    return out


def is_realsense_rig(path: str | Path) -> bool:
    """A calibration file of a rig of recordings (a ``.json`` with ``cameras`` that name recordings)."""
    p = Path(path)
    if p.suffix != ".json" or not p.is_file():
        return False
    try:
        import json

        meta = json.loads(p.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and isinstance(meta.get("cameras"), dict)


def depth_frame_to_camera(name: str, frame: Any, world_T_camera: np.ndarray) -> CameraFrame:
    """A ``pyrealsense2.depth_frame`` (live, played back or injected) as a :class:`CameraFrame`:
    its z16 pixels times its depth units, its stream's intrinsics, the given pose."""
    depth = frame.as_depth_frame() if hasattr(frame, "as_depth_frame") else frame
    intr = depth.profile.as_video_stream_profile().intrinsics
    pixels = np.asanyarray(depth.get_data()).astype(np.float64)
    intrinsics = Intrinsics(fx=float(intr.fx), fy=float(intr.fy), cx=float(intr.ppx), cy=float(intr.ppy), width=int(intr.width), height=int(intr.height))
    return CameraFrame(name, pixels * float(depth.get_units()), intrinsics, world_T_camera)


def read_recording(path: str | Path, name: str, world_T_camera: np.ndarray) -> CameraFrame:
    """The first depth frame of one camera's RealSense recording.

    Raises:
        FramesError: no such file, not a recording librealsense can play, or no depth stream in it.
    """
    rs = _rs()
    path = Path(path)
    if not path.is_file():
        raise FramesError(f"{path}: no such RealSense recording")
    cfg = rs.config()
    pipe = rs.pipeline()
    try:
        cfg.enable_device_from_file(str(path), repeat_playback=False)
        profile = pipe.start(cfg)
    except RuntimeError as exc:
        raise FramesError(f"{path}: not a RealSense recording ({exc})") from None
    try:
        profile.get_device().as_playback().set_real_time(False)
        frames = pipe.wait_for_frames(5000)
        depth = frames.get_depth_frame()
        if not depth:
            raise FramesError(f"{path}: the recording holds no depth stream")
        return depth_frame_to_camera(name, depth, world_T_camera)
    except RuntimeError as exc:
        raise FramesError(f"{path}: no depth frame could be read ({exc})") from None
    finally:
        pipe.stop()


def read_rig(calibration: str | Path) -> list[CameraFrame]:
    """Every camera of a rig of recordings (a calibration file with ``recording`` per camera), by name.

    Raises:
        FramesError: a bad calibration file, a camera without a recording, or an unreadable one.
    """
    cameras = read_calibration(calibration)
    missing = [n for n, c in cameras.items() if "recording" not in c]
    if missing:
        raise FramesError(f"{calibration}: cameras {missing} name no recording (a live rig is read with --realsense SERIAL,...)")
    return [read_recording(c["recording"], name, c["world_T_camera"]) for name, c in sorted(cameras.items())]


def capture_live(serials: Sequence[str], calibration: str | Path, timeout_ms: int = 5000) -> list[CameraFrame]:
    """One depth frame from each live RealSense device of ``serials``, posed by the calibration
    file's camera of that serial (depth units read from each device).

    Raises:
        FramesError: a serial the calibration does not name, or no device with that serial.
    """
    rs = _rs()
    cameras = read_calibration(calibration)
    by_serial = {c.get("serial"): (n, c) for n, c in cameras.items() if c.get("serial")}
    unknown = [s for s in serials if s not in by_serial]
    if unknown:
        raise FramesError(f"{calibration}: no camera with serial {unknown} (its serials: {sorted(by_serial) or 'none'})")
    connected = {d.get_info(rs.camera_info.serial_number) for d in rs.context().query_devices()}
    absent = [s for s in serials if s not in connected]
    if absent:
        raise FramesError(f"no RealSense device with serial {absent} is connected (connected: {sorted(connected) or 'none'})")
    out = []
    for serial in serials:
        name, cam = by_serial[serial]
        cfg, pipe = rs.config(), rs.pipeline()
        cfg.enable_device(serial)
        cfg.enable_stream(rs.stream.depth, rs.format.z16)
        pipe.start(cfg)
        try:
            out.append(depth_frame_to_camera(name, pipe.wait_for_frames(timeout_ms).get_depth_frame(), cam["world_T_camera"]))
        finally:
            pipe.stop()
    return out


class SoftwareDepthCamera:
    """A depth camera with no hardware (``pyrealsense2.software_device``): frames injected by
    :meth:`inject` come out as librealsense frames, to a recorder or a frame queue, exactly as a
    device's would. Used to write recordings and to test the live path with no camera attached."""

    def __init__(self, intrinsics: Intrinsics, depth_scale: float, recording: str | Path | None = None) -> None:
        rs = _rs()
        self._rs = rs
        self.intrinsics, self.depth_scale = intrinsics, float(depth_scale)
        self.device = rs.software_device()
        self.sensor = self.device.add_sensor("Depth")
        intr = rs.intrinsics()
        i = intrinsics
        intr.width, intr.height, intr.ppx, intr.ppy, intr.fx, intr.fy = i.width, i.height, i.cx, i.cy, i.fx, i.fy
        intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
        stream = rs.video_stream()
        stream.type, stream.index, stream.uid, stream.width, stream.height, stream.fps, stream.bpp, stream.fmt = rs.stream.depth, 0, 0, i.width, i.height, 30, 2, rs.format.z16
        stream.intrinsics = intr
        self.profile = self.sensor.add_video_stream(stream)
        self.sensor.add_read_only_option(rs.option.depth_units, self.depth_scale)
        self.recorder = None if recording is None else rs.recorder(str(recording), self.device)
        self.queue = rs.frame_queue(4)
        self.sensor.open(self.profile)
        self.sensor.start(self.queue)
        self._count = 0

    def inject(self, depth: np.ndarray) -> Any:
        """Send metric ``depth`` (H, W) as one z16 frame; returns the frame as received."""
        rs = self._rs
        frame = rs.software_video_frame()
        frame.pixels = np.ascontiguousarray(depth_units(depth, self.depth_scale))
        frame.bpp, frame.stride, frame.timestamp, frame.frame_number = 2, 2 * self.intrinsics.width, float(self._count), self._count
        frame.domain, frame.profile, frame.depth_units = rs.timestamp_domain.hardware_clock, self.profile.as_video_stream_profile(), self.depth_scale
        self.sensor.on_video_frame(frame)
        self._count += 1
        return self.queue.wait_for_frame(5000)

    def close(self) -> None:
        """Stop the sensor; a recording is written when its recorder is released."""
        import time

        time.sleep(0.05)
        self.sensor.stop()
        self.sensor.close()
        self.recorder = None


def write_rig(folder: str | Path, frames: Sequence[CameraFrame], depth_scale: float = 1e-4) -> Path:
    """Record ``frames`` as RealSense recordings (one per camera, through a
    :class:`SoftwareDepthCamera` and librealsense's recorder) and their ``rig.json`` calibration
    file in ``folder``; returns the calibration file. Depth is z16 in units of ``depth_scale``.

    Raises:
        FramesError: ``folder`` already holds a rig.
    """
    import json

    folder = Path(folder)
    if (folder / "rig.json").exists():
        raise FramesError(f"{folder}: already holds a rig (rig.json)")
    folder.mkdir(parents=True, exist_ok=True)
    cameras = {}
    for f in frames:
        recording = folder / f"{f.name}.db3"
        camera = SoftwareDepthCamera(f.intrinsics, depth_scale, recording)
        camera.inject(f.depth)
        camera.close()
        cameras[f.name] = {"world_T_camera": f.world_T_camera.tolist(), "recording": recording.name}
    path = folder / "rig.json"
    path.write_text(json.dumps({"world_frame": "world", "cameras": cameras}, indent=1) + "\n")
    return path


__all__ = ["RECORDING_SUFFIXES", "SoftwareDepthCamera", "capture_live", "depth_frame_to_camera", "is_realsense_rig", "read_calibration", "read_recording", "read_rig", "write_rig"]
