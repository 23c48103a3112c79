"""``useek grasp``: recorded depth frames to a gripper pick pose, with no segmentation handed in."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from useek.cli.common import RerunFile, Threads, _check_outputs, _emit_json, _fail, _threads, app


def _floats(text: Optional[str], count: int, name: str) -> Optional[tuple[float, ...]]:
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        values = ()
    if len(values) != count:
        _fail(f"{name} takes {count} comma-separated numbers, got {text!r}")
    return values


ModelName = Annotated[str, typer.Option(help="Shipped model name (see `useek models`) or student run folder.")]
RuleName = Annotated[str, typer.Option(help="Task-frame rule (a category of useek/manipulation/frame_rules.yaml).")]
JsonOut = Annotated[Optional[Path], typer.Option(help="Write the JSON here (default: print it).")]
UseMasks = Annotated[bool, typer.Option(help="Use the cameras' object masks where every camera has one (then nothing is segmented).")]
Topics = Annotated[Optional[str], typer.Option(help="ROS 2 bag: comma-separated depth Image topics, one per camera (default: every Image topic).")]
InfoTopics = Annotated[Optional[str], typer.Option(help="ROS 2 bag: their CameraInfo topics, in order (default: each topic's namespace + camera_info).")]
Stamp = Annotated[Optional[float], typer.Option(help="ROS 2 bag: take each topic's message nearest this time (s since the epoch; default: the first).")]
BagDepthScale = Annotated[float, typer.Option(help="ROS 2 bag: metres per unit of a 16UC1 depth image (REP 118: 0.001).")]
WorldFrame = Annotated[str, typer.Option(help="ROS 2 bag: the TF frame that is the world.")]
HtmlOffline = Annotated[bool, typer.Option("--html-offline", help="Embed plotly.js in the --html view (about 3.5 MB more; default: loaded from its CDN, a file under 1 MB).")]


def _bag_selection(topics: Optional[str], info_topics: Optional[str], stamp: Optional[float], depth_scale: float, world_frame: str):
    from useek.perception.ros2_bag import BagSelection

    split = lambda text: None if text is None else tuple(t.strip() for t in text.split(",") if t.strip())  # noqa: E731
    return BagSelection(split(topics), split(info_topics), None if stamp is None else int(round(stamp * 1e9)), depth_scale, world_frame)


@app.command()
def grasp(
    frames: Annotated[Path, typer.Argument(help="Scene: a folder of recorded frames (per camera: NAME.json, 16-bit depth PNG), a ROS 2 bag (its folder or .mcap / .db3 file), or a RealSense rig's calibration file (.json: each camera's pose and recording; with --realsense, live devices).")],
    model: ModelName,
    rule: RuleName,
    demo: Path = typer.Option(..., help="Demo file (JSON: gripper_pose, keypoints, frames or cloud; `useek sim record` writes demo/demo.json)."),
    out: JsonOut = None,
    html: Optional[Path] = typer.Option(None, help="Also write an interactive view: fused scene, chosen cluster, keypoints, task frame, gripper."),
    near: Optional[str] = typer.Option(None, help="X,Y,Z: take the cluster nearest this world point (default: the largest cluster)."),
    box_min: str = typer.Option("0.15,-0.6,-0.1", help="Workspace box corner X,Y,Z (world, m)."),
    box_max: str = typer.Option("1.0,0.6,1.2", help="Workspace box corner X,Y,Z (world, m)."),
    masks: UseMasks = True,
    topics: Topics = None,
    info_topics: InfoTopics = None,
    stamp: Stamp = None,
    bag_depth_scale: BagDepthScale = 0.001,
    world_frame: WorldFrame = "world",
    html_offline: HtmlOffline = False,
    rerun: RerunFile = None,
    realsense: Optional[str] = typer.Option(None, "--realsense", help="SERIAL,...: capture one frame from each live RealSense device, posed by FRAMES, the rig's calibration file."),
    threads: Threads = 1,
) -> None:
    """Depth frames -> object cloud (workspace crop, RANSAC support plane, clusters) -> keypoints
    -> task frame -> the demo grasp transferred. Prints `{"keypoints", "semantic_keypoints",
    "task_frame", "pick_pose", "pre_grasp_pose", "pick_pose_ros", "pre_grasp_pose_ros",
    "task_frame_ros", "scene": {counts, seconds, plane}, "seconds"}`, poses as 4x4
    world_T_frame and (the _ros ones) as position + quaternion x, y, z, w in frame world."""
    from useek.perception.grasp import grasp_from_frames, grasp_html
    from useek.perception.segmentation import SceneSettings

    _threads(threads)
    _check_outputs(out=out, html=html, rerun=rerun)
    point = _floats(near, 3, "--near")
    try:
        settings = SceneSettings(_floats(box_min, 3, "--box-min"), _floats(box_max, 3, "--box-max"), select="nearest" if point else "largest", near=point)
        bag = _bag_selection(topics, info_topics, stamp, bag_depth_scale, world_frame)
        live = None if realsense is None else [s.strip() for s in realsense.split(",") if s.strip()]
        result = grasp_from_frames(frames, model, rule, demo, settings, use_masks=masks, bag=bag, live=live)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    text = json.dumps({**result.to_dict(), "frames": str(frames), "model": model, "rule": rule}, indent=1)
    _emit_json(text, out, "pick pose")
    if html is not None:
        grasp_html(result, html, title=f"{frames.name}: {rule} grasp", offline=html_offline)
    if rerun is not None:
        from useek.rerun_views import log_grasp

        log_grasp(rerun, result)


@app.command()
def place(
    frames: Annotated[Path, typer.Argument(help="Recorded frames of the object held in the hand: a frames folder or a ROS 2 bag (as `useek grasp` reads).")],
    joints: Annotated[Path, typer.Option(help="Joint state file (JSON: joints by name or in URDF order, optional base pose) at which the frames were taken.")],
    model: ModelName,
    rule: RuleName,
    demo: Path = typer.Option(..., help="Demo file (JSON: gripper_pose, keypoints, frames or cloud)."),
    target: Path = typer.Option(..., help="The target: a frames folder of the object at the target pose, or a cloud file (world frame)."),
    urdf: Optional[Path] = typer.Option(None, help="The robot's URDF (default: the Franka Panda of pybullet_data)."),
    hand_link: Optional[str] = typer.Option(None, help="The URDF link whose pose is the hand (default: panda_grasptarget)."),
    margin: float = typer.Option(0.01, min=0.0, help="Inflation of the robot's collision shapes in the self-filter (m)."),
    out: JsonOut = None,
    html: Optional[Path] = typer.Option(None, help="Also write an interactive view: held object, keypoints, frames, target, gripper now and at the place."),
    target_near: Optional[str] = typer.Option(None, help="X,Y,Z: a target frames folder's cluster nearest this world point (default: the largest)."),
    masks: UseMasks = True,
    topics: Topics = None,
    info_topics: InfoTopics = None,
    stamp: Stamp = None,
    bag_depth_scale: BagDepthScale = 0.001,
    world_frame: WorldFrame = "world",
    html_offline: HtmlOffline = False,
    rerun: RerunFile = None,
    threads: Threads = 1,
) -> None:
    """The closed-loop place from frames of the object in the hand: robot self-filter (URDF
    collision shapes posed by the joint state) -> the cluster nearest the hand -> keypoints -> the
    object's task frame now; the target's frame from its frames or cloud; the place pose
    target_frame x inv(frame_now) x hand_now. Prints `{"place_pose", "pre_place_pose",
    "place_pose_ros", "object_frame", "hand_pose", "target_frame", "keypoints", "held", "seconds"}`,
    poses as 4x4 world_T_frame (and position + quaternion x, y, z, w for ROS)."""
    from useek.perception.in_hand import InHandSettings
    from useek.perception.place import place_from_frames, place_html
    from useek.perception.segmentation import SceneSettings

    _threads(threads)
    _check_outputs(out=out, html=html, rerun=rerun)
    point = _floats(target_near, 3, "--target-near")
    try:
        target_settings = SceneSettings(select="nearest" if point else "largest", near=point)
        result = place_from_frames(
            frames, joints, model, rule, demo, target, robot=urdf, hand_link=hand_link, in_hand=InHandSettings(margin=margin), target_settings=target_settings,
            use_masks=masks, bag=_bag_selection(topics, info_topics, stamp, bag_depth_scale, world_frame),
        )
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    text = json.dumps({**result.to_dict(), "frames": str(frames), "model": model, "rule": rule}, indent=1)
    _emit_json(text, out, "place pose")
    if html is not None:
        place_html(result, html, title=f"{frames.name}: {rule} place", offline=html_offline)
    if rerun is not None:
        from useek.rerun_views import log_place

        log_place(rerun, result)
