"""Sources of frames beside the frames folder, with no ROS install and no camera: ROS 2 bags
(MCAP, sqlite3, written with rosbags) and RealSense recordings and software devices; each
read back to the frames folder's cloud and pick; bad bags refused with a message naming what is
missing."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

pytest.importorskip("rosbags")

from useek.geometry.transforms import make_transform  # noqa: E402
from useek.perception.frames import CameraFrame, FramesError, Intrinsics, read_frames, write_frames  # noqa: E402
from useek.perception.ros2_bag import BagSelection, info_topic_of, read_ros2_bag, write_ros2_bag  # noqa: E402
from useek.perception.sources import read_scene  # noqa: E402


def _frames(count: int = 2) -> list[CameraFrame]:
    """``count`` cameras looking down at a tilted plane, in different poses."""
    out = []
    intr = Intrinsics(fx=80.0, fy=80.0, cx=31.5, cy=23.5, width=64, height=48)
    for i in range(count):
        yaw = 0.4 * i
        R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]) @ np.diag([1.0, -1.0, -1.0])
        v, u = np.mgrid[0:48, 0:64]
        depth = 0.8 + 0.002 * u + 0.001 * v
        depth[:4, :4] = 0.0  # no measurement
        out.append(CameraFrame(f"cam{i}", depth, intr, make_transform(R, [0.5 + 0.05 * i, 0.0, 1.0])))
    return out


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_reads_back_the_frames_folder_s_depth_intrinsics_and_poses(tmp_path, storage):
    frames = _frames()
    write_frames(tmp_path / "folder", frames, depth_scale=0.001)
    write_ros2_bag(tmp_path / "bag", frames, stamp_ns=5_000_000_000, depth_scale=0.001, storage=storage)
    folder = read_frames(tmp_path / "folder")
    bag = read_scene(tmp_path / "bag")
    assert [f.name for f in bag] == ["cam0_depth_image_raw", "cam1_depth_image_raw"]
    for a, b in zip(folder, bag):
        np.testing.assert_array_equal(a.depth, b.depth)  # 16-bit at the same scale: the same depth
        assert a.intrinsics == b.intrinsics
        np.testing.assert_allclose(a.world_T_camera, b.world_T_camera, atol=1e-12)
    # one camera by topic, at a stamp, its CameraInfo named
    one = read_ros2_bag(tmp_path / "bag", BagSelection(topics=("/cam1/depth/image_raw",), info_topics=("/cam1/depth/camera_info",), stamp_ns=4_000_000_000))
    assert len(one) == 1 and np.array_equal(one[0].depth, folder[1].depth)


@pytest.mark.slow
def test_the_grasp_from_a_bag_is_the_grasp_from_the_folder(tmp_path):
    """A simulated scene recorded as a frames folder and as a ROS 2 bag (`sim record --format
    frames,ros2-bag`) gives the same pick, to 1e-6 m and 1e-6 rad, with no masks; and a demo
    recorded as a bag alone gives the same pick as the folder's demo."""
    pytest.importorskip("pybullet")
    from useek.data.synthetic.dataset import generate_dataset
    from useek.geometry.transforms import pose_error
    from useek.perception.grasp import grasp_from_frames
    from useek.sim.scene_keypoints import record_scenes

    data = tmp_path / "data"
    generate_dataset("airplane", 12, data, seed=3, workers=1, progress=False)
    rec = tmp_path / "rec"
    record_scenes("airplane", data, rec, 1, distractors=0, formats=("frames", "ros2-bag"))
    bag_only = tmp_path / "bag_only"
    record_scenes("airplane", data, bag_only, 1, distractors=0, formats=("ros2-bag",))
    assert json.loads((bag_only / "demo" / "demo.json").read_text())["frames"] == "ros2_bag"
    scale = BagSelection(depth_scale=1e-4)  # the recording's depth unit
    folder = grasp_from_frames(rec / "scene_0000", "airplane", "airplane", rec / "demo" / "demo.json", use_masks=False)
    for scene, demo in ((rec / "scene_0000" / "ros2_bag", rec / "demo" / "demo.json"), (bag_only / "scene_0000" / "ros2_bag", bag_only / "demo" / "demo.json")):
        bag = grasp_from_frames(scene, "airplane", "airplane", demo, use_masks=False, bag=scale)
        position, rotation = pose_error(bag.pick, folder.pick)
        assert position < 1e-6 and rotation < 1e-6, (position, rotation)
        assert bag.seconds["read_frames"] <= 0.2


def test_a_recorded_scene_reads_the_same_from_its_bag_and_is_fast(tmp_path):
    """A scene written in both formats (what `useek sim record --format frames,ros2-bag` does)
    fuses to the same points from either, and reading a four-camera scene from the bag takes at
    most 0.2 s."""
    from useek.perception.fusion import fuse_frames
    from useek.sim.scene_keypoints import write_scene

    frames = _frames(4)
    write_scene(tmp_path / "scene", frames, 0.001, ("frames", "ros2-bag"))
    start = time.perf_counter()
    bag = read_scene(tmp_path / "scene" / "ros2_bag")
    seconds = time.perf_counter() - start
    assert len(bag) == 4 and seconds <= 0.2, seconds
    folder = read_frames(tmp_path / "scene")
    np.testing.assert_allclose(fuse_frames(folder).points, fuse_frames(bag).points, atol=1e-9)


def _bag_with(tmp_path, name: str, edit) -> str:
    """A bag of one camera, with ``edit`` applied to the writer's messages before writing."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    t = store.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="cam_optical")
    image = t["sensor_msgs/msg/Image"](header=header, height=2, width=2, encoding="16UC1", is_bigendian=0, step=4, data=np.arange(8, dtype=np.uint8))
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    info = t["sensor_msgs/msg/CameraInfo"](header=header, height=2, width=2, distortion_model="", d=np.zeros(0), k=np.array([1.0, 0, 0.5, 0, 1.0, 0.5, 0, 0, 1]),
                                           r=np.eye(3).reshape(-1), p=np.zeros(12), binning_x=0, binning_y=0, roi=roi)
    tf = t["geometry_msgs/msg/TransformStamped"](header=t["std_msgs/msg/Header"](stamp=header.stamp, frame_id="world"), child_frame_id="cam_optical",
                                                transform=t["geometry_msgs/msg/Transform"](translation=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=1.0),
                                                                                           rotation=t["geometry_msgs/msg/Quaternion"](x=1.0, y=0.0, z=0.0, w=0.0)))
    messages = {"/cam/depth/image_raw": ("sensor_msgs/msg/Image", image), "/cam/depth/camera_info": ("sensor_msgs/msg/CameraInfo", info),
                "/tf_static": ("tf2_msgs/msg/TFMessage", t["tf2_msgs/msg/TFMessage"](transforms=[tf]))}
    edit(messages, t)
    path = tmp_path / name
    with Writer(path, version=9) as writer:
        for topic, (kind, msg) in messages.items():
            conn = writer.add_connection(topic, kind, typestore=store)
            writer.write(conn, 0, store.serialize_cdr(msg, kind))
    return str(path)


def test_a_hand_made_bag_is_read(tmp_path):
    frames = read_scene(_bag_with(tmp_path, "ok", lambda m, t: None), BagSelection(depth_scale=0.001))
    assert frames[0].depth.shape == (2, 2) and frames[0].depth[1, 1] == pytest.approx((7 * 256 + 6) * 0.001)
    np.testing.assert_allclose(frames[0].world_T_camera, make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 1.0]), atol=1e-12)


@pytest.mark.parametrize(
    ("edit", "selection", "message"),
    [
        (lambda m, t: None, BagSelection(topics=("/front/depth",)), r"no depth image topic \['/front/depth'\] in the bag \(its Image topics: /cam/depth/image_raw\)"),
        (lambda m, t: m.pop("/cam/depth/camera_info"), None, "no CameraInfo for /cam/depth/image_raw: topic /cam/depth/camera_info is not in the bag"),
        (lambda m, t: setattr(m["/cam/depth/image_raw"][1], "encoding", "rgb8"), None, "depth encoding 'rgb8': expected one of 16UC1, 32FC1"),
        (lambda m, t: m.pop("/tf_static"), None, "the TF tree does not connect camera frame 'cam_optical' to 'world'"),
        (lambda m, t: setattr(m["/tf_static"][1].transforms[0].header, "frame_id", "odom"), None, r"chain cam_optical -> odom"),
    ],
)
def test_bad_bags_are_refused_naming_what_is_missing(tmp_path, edit, selection, message):
    with pytest.raises(FramesError, match=message):
        read_scene(_bag_with(tmp_path, "bad", edit), selection)


def test_not_a_bag_and_misplaced_options_are_refused(tmp_path):
    (tmp_path / "x.bag").write_bytes(b"\0")
    with pytest.raises(FramesError, match="a RealSense recording of one camera: give its rig.s calibration file"):
        read_scene(tmp_path / "x.bag")
    write_frames(tmp_path / "folder", _frames(1))
    with pytest.raises(FramesError, match="but this is not a ROS 2 bag"):
        read_scene(tmp_path / "folder", BagSelection(topics=("/a",)))
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "metadata.yaml").write_text("not: [a, bag")
    with pytest.raises(FramesError, match="not a readable ROS 2 bag"):
        read_scene(tmp_path / "broken")
    with pytest.raises(FramesError, match="already exists"):
        write_ros2_bag(tmp_path / "folder", _frames(1))
    assert info_topic_of("/cam/depth/image_raw") == "/cam/depth/camera_info"


def test_grasp_cli_refuses_a_bad_bag_in_one_line(tmp_path, capsys):
    from useek.cli import main

    bad = _bag_with(tmp_path, "bad", lambda m, t: m.pop("/cam/depth/camera_info"))
    keypoints = {str(i): [0.1 * i, 0.0, 0.0] for i in range(4)}
    (tmp_path / "demo.json").write_text(json.dumps({"gripper_pose": np.eye(4).tolist(), "keypoints": keypoints, "cloud": "demo.npy"}))
    np.save(tmp_path / "demo.npy", np.random.default_rng(0).normal(size=(100, 3)))
    with pytest.raises(SystemExit) as exit_info:
        main(["grasp", bad, "--model", "knife", "--rule", "knife", "--demo", str(tmp_path / "demo.json")])
    printed = capsys.readouterr().out
    assert exit_info.value.code == 2 and "no CameraInfo for /cam/depth/image_raw" in printed and "Traceback" not in printed
    with pytest.raises(SystemExit) as exit_info:
        main(["grasp", bad, "--model", "knife", "--rule", "knife", "--demo", str(tmp_path / "demo.json"), "--bag-depth-scale", "0"])
    assert exit_info.value.code == 2 and "depth_scale must be positive" in capsys.readouterr().out


@pytest.mark.slow
def test_a_realsense_rig_and_a_software_device_give_the_folder_s_pick(tmp_path):
    """The same simulated scene recorded as RealSense recordings (through a software device and
    librealsense's recorder) and as a frames folder: the same pick to 1e-6 m / 1e-6 rad; and the
    live path's frame conversion, fed software-device frames, gives the folder's depth."""
    pytest.importorskip("pyrealsense2")
    pytest.importorskip("pybullet")
    from useek.data.synthetic.dataset import generate_dataset
    from useek.geometry.transforms import pose_error
    from useek.perception.grasp import grasp_from_frames
    from useek.perception.realsense import read_calibration, read_recording
    from useek.sim.scene_keypoints import RIG_FILE, record_scenes

    data = tmp_path / "data"
    generate_dataset("airplane", 12, data, seed=3, workers=1, progress=False)
    rec = tmp_path / "rec"
    record_scenes("airplane", data, rec, 1, distractors=0, formats=("frames", "realsense"))
    folder = grasp_from_frames(rec / "scene_0000", "airplane", "airplane", rec / "demo" / "demo.json", use_masks=False)
    rig = grasp_from_frames(rec / "scene_0000" / RIG_FILE, "airplane", "airplane", rec / "demo" / "demo.json", use_masks=False)
    position, rotation = pose_error(rig.pick, folder.pick)
    assert position < 1e-6 and rotation < 1e-6, (position, rotation)
    cameras = read_calibration(rec / "scene_0000" / RIG_FILE)
    frames = {f.name: f for f in read_frames(rec / "scene_0000")}
    name, cam = sorted(cameras.items())[0]
    played = read_recording(cam["recording"], name, cam["world_T_camera"])
    np.testing.assert_allclose(played.depth, frames[name].depth, atol=1e-9)
    with pytest.raises(FramesError, match="give its rig's calibration file"):
        read_scene(cam["recording"])
    with pytest.raises(FramesError, match="no camera with serial"):
        read_scene(rec / "scene_0000" / RIG_FILE, live=["000"])


def test_a_live_software_device_frame_becomes_the_camera_frame_it_carries():
    """What capture_live does with each device's frame, on a frame injected by a
    pyrealsense2.software_device (no camera attached): the depth, units and intrinsics come back."""
    pytest.importorskip("pyrealsense2")
    from useek.perception.realsense import SoftwareDepthCamera, depth_frame_to_camera

    source = _frames(1)[0]
    camera = SoftwareDepthCamera(source.intrinsics, 0.001)
    got = depth_frame_to_camera("cam0", camera.inject(source.depth), source.world_T_camera)
    camera.close()
    i = source.intrinsics
    np.testing.assert_allclose(got.depth, np.rint(source.depth / 0.001) * 0.001, atol=1e-7)
    assert got.intrinsics == i
