"""Depth cameras from a ROS 2 bag (MCAP or sqlite3), with no ROS install (``rosbags``).

A camera is a depth ``sensor_msgs/msg/Image`` topic (encoding ``16UC1``, in units of
``depth_scale`` metres: REP 118's millimetres by default, or ``32FC1`` in metres), the
``sensor_msgs/msg/CameraInfo`` of the same namespace (``.../image_raw`` -> ``.../camera_info``,
or named), and the camera's pose: the transforms of ``/tf_static`` and ``/tf`` chained from the
image's ``frame_id`` up to the world frame. Of each topic, the message nearest the given time
stamp is taken (by the bag's record time; the first message when no stamp is given). Camera axes
are ROS's optical-frame convention, the same as OpenCV's (x right, y down, z forward).

:func:`write_ros2_bag` writes a scene in that layout (one ``/tf_static`` message), so that a
recorded scene can go through the whole path before a robot exists.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from useek.perception.frames import CameraFrame, FramesError, Intrinsics, check_rigid, depth_units

#: The message types this module reads and writes.
IMAGE, INFO, TF = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "tf2_msgs/msg/TFMessage"
#: Depth encodings read: 16-bit units of ``depth_scale`` metres, or 32-bit float metres.
DEPTH_ENCODINGS = ("16UC1", "32FC1")


@dataclass(frozen=True)
class BagSelection:
    """Which messages of a bag make the scene.

    Attributes:
        topics: the depth image topics, one per camera (default: every Image topic).
        info_topics: their CameraInfo topics, in the same order (default: each image topic's
            namespace with ``camera_info``).
        stamp_ns: the time (ns) whose nearest message of each topic is taken (default: the first).
        depth_scale: metres per unit of a ``16UC1`` depth image.
        world_frame: the TF frame that is the world.
    """

    topics: tuple[str, ...] | None = None
    info_topics: tuple[str, ...] | None = None
    stamp_ns: int | None = None
    depth_scale: float = 0.001
    world_frame: str = "world"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.depth_scale) and self.depth_scale > 0):
            raise FramesError(f"depth_scale must be positive, got {self.depth_scale}")
        if self.info_topics is not None and (self.topics is None or len(self.info_topics) != len(self.topics)):
            raise FramesError("info_topics needs topics, one CameraInfo topic per depth topic")


def is_ros2_bag(path: str | Path) -> bool:
    """A rosbag2 folder (with ``metadata.yaml``) or an ``.mcap`` / ``.db3`` file of one."""
    p = Path(path)
    return (p.is_dir() and (p / "metadata.yaml").is_file()) or (p.is_file() and p.suffix in (".mcap", ".db3"))


def _bag_folder(path: Path) -> Path:
    folder = path if path.is_dir() else path.parent
    if not (folder / "metadata.yaml").is_file():
        raise FramesError(f"{path}: not a ROS 2 bag (a rosbag2 folder holds metadata.yaml beside its .mcap or .db3 files)")
    return folder


def info_topic_of(topic: str) -> str:
    """The CameraInfo topic beside an image topic: ``/cam/depth/image_raw`` -> ``/cam/depth/camera_info``."""
    return topic.rsplit("/", 1)[0] + "/camera_info" if "/" in topic.strip("/") else "/camera_info"


def _distance(recorded: int, stamp: int | None) -> int:
    """How far a message recorded at ``recorded`` is from the wanted ``stamp`` (None: the first)."""
    return recorded if stamp is None else abs(recorded - stamp)


def _matrix(transform) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    q = transform.rotation
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = [transform.translation.x, transform.translation.y, transform.translation.z]
    return T


def _world_T(frame: str, edges: dict[str, tuple[str, np.ndarray]], world: str, where: str) -> np.ndarray:
    """``world_T_frame`` by chaining the TF edges (child -> (parent, parent_T_child))."""
    T, chain, at = np.eye(4), [frame], frame
    while at != world:
        if at not in edges or len(chain) > len(edges) + 1:
            known = ", ".join(sorted(set(edges) | {p for p, _ in edges.values()})) or "none"
            raise FramesError(f"{where}: the TF tree does not connect camera frame {frame!r} to {world!r} (chain {' -> '.join(chain)}; frames: {known})")
        parent, parent_T_child = edges[at]
        T = parent_T_child @ T
        at = parent
        chain.append(at)
    return T


def _depth(msg, scale: float, where: str) -> np.ndarray:
    if msg.encoding not in DEPTH_ENCODINGS:
        raise FramesError(f"{where}: depth encoding {msg.encoding!r}: expected one of {', '.join(DEPTH_ENCODINGS)}")
    kind = np.dtype(">u2" if msg.is_bigendian else "<u2") if msg.encoding == "16UC1" else np.dtype(">f4" if msg.is_bigendian else "<f4")
    raw = np.frombuffer(np.asarray(msg.data, dtype=np.uint8).tobytes(), dtype=np.uint8)
    if msg.step < msg.width * kind.itemsize or raw.size < msg.step * msg.height:
        raise FramesError(f"{where}: image data of {raw.size} bytes does not hold {msg.height} rows of step {msg.step}")
    rows = raw[: msg.step * msg.height].reshape(msg.height, msg.step)[:, : msg.width * kind.itemsize]
    values = np.ascontiguousarray(rows).view(kind).reshape(msg.height, msg.width).astype(np.float64)
    if msg.encoding == "16UC1":
        return values * scale
    return np.where(np.isfinite(values) & (values > 0), values, 0.0)


def read_ros2_bag(path: str | Path, selection: BagSelection | None = None) -> list[CameraFrame]:
    """The cameras of a ROS 2 bag (see the module docstring), sorted by topic.

    Raises:
        FramesError: not a bag, a named topic or its CameraInfo missing, an unsupported depth
            encoding, or a camera whose frame the TF tree does not connect to the world.
    """
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    sel = selection or BagSelection()
    where = str(path)
    folder = _bag_folder(Path(path))
    store = get_typestore(Stores.ROS2_HUMBLE)
    try:
        reader = Reader(folder)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several kinds for a malformed bag
        raise FramesError(f"{where}: not a readable ROS 2 bag ({type(exc).__name__}: {exc})") from None
    try:
        by_topic = {c.topic: c for c in reader.connections}
        images = sorted(t for t, c in by_topic.items() if c.msgtype == IMAGE)
        topics = list(sel.topics) if sel.topics is not None else images
        missing = [t for t in topics if t not in by_topic]
        if missing or not topics:
            raise FramesError(f"{where}: no depth image topic {missing or ''} in the bag (its Image topics: {', '.join(images) or 'none'})")
        infos = list(sel.info_topics) if sel.info_topics is not None else [info_topic_of(t) for t in topics]
        for topic, info in zip(topics, infos):
            if info not in by_topic:
                raise FramesError(f"{where}: no CameraInfo for {topic}: topic {info} is not in the bag (--info-topics names it)")
        wanted = [by_topic[t] for t in {*topics, *infos}] + [c for c in reader.connections if c.msgtype == TF]
        nearest: dict[str, tuple[int, bytes]] = {}  # per image and info topic, only the message nearest the stamp is kept
        tf_messages: list[tuple[int, bytes, str]] = []
        for connection, stamp, raw in reader.messages(connections=wanted):
            if connection.msgtype == TF:
                tf_messages.append((stamp, bytes(raw), connection.topic))
            elif connection.topic not in nearest or _distance(stamp, sel.stamp_ns) < nearest[connection.topic][0]:
                nearest[connection.topic] = (_distance(stamp, sel.stamp_ns), bytes(raw))
        edges: dict[str, tuple[str, np.ndarray]] = {}
        tf_messages.sort(key=lambda m: m[0])
        for stamp, raw, topic in tf_messages:  # static first-to-last, then /tf up to the stamp: the latest edge wins
            if topic != "/tf_static" and sel.stamp_ns is not None and stamp > sel.stamp_ns:
                continue
            for t in store.deserialize_cdr(raw, TF).transforms:
                edges[t.child_frame_id] = (t.header.frame_id, _matrix(t.transform))
        frames = []
        for topic, info in zip(topics, infos):
            if topic not in nearest:
                raise FramesError(f"{where}: topic {topic} holds no message")
            if info not in nearest:
                raise FramesError(f"{where}: no CameraInfo for {topic}: topic {info} holds no message")
            image = store.deserialize_cdr(nearest[topic][1], IMAGE)
            cam = store.deserialize_cdr(nearest[info][1], INFO)
            k = np.asarray(cam.k, dtype=np.float64)
            if (cam.width, cam.height) != (image.width, image.height):
                raise FramesError(f"{where}: {info} is {cam.width}x{cam.height}, the depth image {image.width}x{image.height}")
            intrinsics = Intrinsics(fx=k[0], fy=k[4], cx=k[2], cy=k[5], width=int(image.width), height=int(image.height))
            frame_id = image.header.frame_id or cam.header.frame_id
            pose = check_rigid(_world_T(frame_id, edges, sel.world_frame, f"{where}: {topic}"), f"{where}: {topic}: world_T_camera")
            frames.append(CameraFrame(topic.strip("/").replace("/", "_"), _depth(image, sel.depth_scale, f"{where}: {topic}"), intrinsics, pose))
        return frames
    finally:
        reader.close()


def write_ros2_bag(
    path: str | Path, frames: Sequence[CameraFrame], stamp_ns: int = 0, depth_scale: float = 0.001, storage: str = "mcap", world_frame: str = "world"
) -> Path:
    """Write ``frames`` as a ROS 2 bag folder at ``path``: per camera ``NAME``, ``/NAME/depth/image_raw``
    (``16UC1`` in units of ``depth_scale``), ``/NAME/depth/camera_info`` and the transform
    ``world_frame`` -> ``NAME_optical_frame`` on ``/tf_static``; all at ``stamp_ns``. Masks and
    RGB are not written. Returns ``path``.

    Raises:
        FramesError: ``path`` exists, or an unknown storage (``mcap`` or ``sqlite3``).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    from scipy.spatial.transform import Rotation

    if storage not in ("mcap", "sqlite3"):
        raise FramesError(f"storage must be mcap or sqlite3, got {storage!r}")
    path = Path(path)
    if path.exists():
        raise FramesError(f"{path}: already exists (a bag is written into a new folder)")
    store = get_typestore(Stores.ROS2_HUMBLE)
    types = store.types
    Time, Header = types["builtin_interfaces/msg/Time"], types["std_msgs/msg/Header"]
    stamp = Time(sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        tf_conn = writer.add_connection("/tf_static", TF, typestore=store)
        transforms = []
        for f in frames:
            optical = f"{f.name}_optical_frame"
            header = Header(stamp=stamp, frame_id=optical)
            units = depth_units(f.depth, depth_scale)
            image = types[IMAGE](header=header, height=f.intrinsics.height, width=f.intrinsics.width, encoding="16UC1", is_bigendian=0,
                                 step=2 * f.intrinsics.width, data=np.frombuffer(units.astype("<u2").tobytes(), dtype=np.uint8))
            i = f.intrinsics
            k = np.array([i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0])
            p = np.array([i.fx, 0.0, i.cx, 0.0, 0.0, i.fy, i.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
            info = types[INFO](header=header, height=i.height, width=i.width, distortion_model="plumb_bob", d=np.zeros(5), k=k, r=np.eye(3).reshape(-1), p=p,
                               binning_x=0, binning_y=0, roi=types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
            for topic, msgtype, msg in ((f"/{f.name}/depth/image_raw", IMAGE, image), (f"/{f.name}/depth/camera_info", INFO, info)):
                conn = writer.add_connection(topic, msgtype, typestore=store)
                writer.write(conn, stamp_ns, store.serialize_cdr(msg, msgtype))
            q = Rotation.from_matrix(f.world_T_camera[:3, :3]).as_quat()
            t = f.world_T_camera[:3, 3]
            transforms.append(types["geometry_msgs/msg/TransformStamped"](
                header=Header(stamp=stamp, frame_id=world_frame), child_frame_id=optical,
                transform=types["geometry_msgs/msg/Transform"](
                    translation=types["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2]),
                    rotation=types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            ))
        writer.write(tf_conn, stamp_ns, store.serialize_cdr(types[TF](transforms=transforms), TF))
    return path


__all__ = ["BagSelection", "DEPTH_ENCODINGS", "info_topic_of", "is_ros2_bag", "read_ros2_bag", "write_ros2_bag"]
