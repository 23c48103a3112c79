"""``useek grasp``: recorded depth frames to a gripper pick pose, with no segmentation handed in."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from useek.cli.common import Threads, _check_outputs, _emit_json, _fail, _threads, app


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


@app.command()
def grasp(
    frames: Path = typer.Argument(..., help="Scene folder of recorded frames (per camera: NAME.json, 16-bit depth PNG; see the README)."),
    model: str = typer.Option(..., help="Shipped model name (see `useek models`) or student run folder."),
    rule: str = typer.Option(..., help="Task-frame rule (a category of useek/manipulation/frame_rules.yaml)."),
    demo: Path = typer.Option(..., help="Demo file (JSON: gripper_pose, keypoints, frames or cloud; `useek sim record` writes demo/demo.json)."),
    out: Optional[Path] = typer.Option(None, help="Write the JSON here (default: print it)."),
    html: Optional[Path] = typer.Option(None, help="Also write an interactive view: fused scene, chosen cluster, keypoints, task frame, gripper."),
    near: Optional[str] = typer.Option(None, help="X,Y,Z: take the cluster nearest this world point (default: the largest cluster)."),
    box_min: str = typer.Option("0.15,-0.6,-0.1", help="Workspace box corner X,Y,Z (world, m)."),
    box_max: str = typer.Option("1.0,0.6,1.2", help="Workspace box corner X,Y,Z (world, m)."),
    masks: bool = typer.Option(True, help="Use the cameras' object masks where every camera has one (then nothing is segmented)."),
    threads: Threads = 1,
) -> None:
    """Depth frames -> object cloud (workspace crop, RANSAC support plane, clusters) -> keypoints
    -> task frame -> the demo grasp transferred. Prints `{"keypoints", "semantic_keypoints",
    "task_frame", "pick_pose", "pre_grasp_pose", "scene": {counts, seconds, plane}, "seconds"}`,
    poses as 4x4 world_T_frame."""
    from useek.perception.grasp import grasp_from_frames, grasp_html
    from useek.perception.segmentation import SceneSettings

    _threads(threads)
    _check_outputs(out=out, html=html)
    point = _floats(near, 3, "--near")
    try:
        settings = SceneSettings(_floats(box_min, 3, "--box-min"), _floats(box_max, 3, "--box-max"), select="nearest" if point else "largest", near=point)
        result = grasp_from_frames(frames, model, rule, demo, settings, use_masks=masks)
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    text = json.dumps({**result.to_dict(), "frames": str(frames), "model": model, "rule": rule}, indent=1)
    _emit_json(text, out, "pick pose")
    if html is not None:
        grasp_html(result, html, title=f"{frames.name}: {rule} grasp")


@app.command()
def place(
    frames: Path = typer.Argument(..., help="Folder of recorded frames of the object held in the hand (format of `useek grasp`)."),
    joints: Path = typer.Option(..., help="Joint state file (JSON: joints by name or in URDF order, optional base pose) at which the frames were taken."),
    model: str = typer.Option(..., help="Shipped model name (see `useek models`) or student run folder."),
    rule: str = typer.Option(..., help="Task-frame rule (a category of useek/manipulation/frame_rules.yaml)."),
    demo: Path = typer.Option(..., help="Demo file (JSON: gripper_pose, keypoints, frames or cloud)."),
    target: Path = typer.Option(..., help="The target: a frames folder of the object at the target pose, or a cloud file (world frame)."),
    urdf: Optional[Path] = typer.Option(None, help="The robot's URDF (default: the Franka Panda of pybullet_data)."),
    hand_link: Optional[str] = typer.Option(None, help="The URDF link whose pose is the hand (default: panda_grasptarget)."),
    margin: float = typer.Option(0.01, min=0.0, help="Inflation of the robot's collision shapes in the self-filter (m)."),
    out: Optional[Path] = typer.Option(None, help="Write the JSON here (default: print it)."),
    html: Optional[Path] = typer.Option(None, help="Also write an interactive view: held object, keypoints, frames, target, gripper now and at the place."),
    target_near: Optional[str] = typer.Option(None, help="X,Y,Z: a target frames folder's cluster nearest this world point (default: the largest)."),
    masks: bool = typer.Option(True, help="Use the cameras' object masks where every camera has one."),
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
    _check_outputs(out=out, html=html)
    point = _floats(target_near, 3, "--target-near")
    try:
        target_settings = SceneSettings(select="nearest" if point else "largest", near=point)
        result = place_from_frames(
            frames, joints, model, rule, demo, target, robot=urdf, hand_link=hand_link, in_hand=InHandSettings(margin=margin), target_settings=target_settings,
            use_masks=masks,
        )
    except (ValueError, FileNotFoundError) as exc:
        _fail(str(exc))
    text = json.dumps({**result.to_dict(), "frames": str(frames), "model": model, "rule": rule}, indent=1)
    _emit_json(text, out, "place pose")
    if html is not None:
        place_html(result, html, title=f"{frames.name}: {rule} place")
