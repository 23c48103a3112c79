"""Recorded simulated scenes (``useek sim record``) and the keypoint comparison on them
(``useek sim scene-keypoints``): the same objects' keypoints from the segmented cloud (the
recorded masks) and from the scene path (no mask: table visible, distractors around).

A recorded scene holds one test instance of a category in the task's random initial pose (held
by a support), ``distractors`` test shapes of other categories standing on the table, and the
four corner cameras' frames (:mod:`useek.perception.frames`, with the object's mask), plus a
``truth.json`` the frames reader ignores: the object's ground-truth keypoints, the evaluation
threshold, and where the object was put (the point the scene path picks the nearest cluster to).
``demo/`` holds the demo object alone in its demo pose and ``demo.json`` (the demo grasp and the
demo's keypoints that name the detector's channels) for ``useek grasp``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from useek.sim.cameras import CameraSettings, corner_cameras
from useek.sim.recording import WORKSPACE_MAX, WORKSPACE_MIN, footprint, place_distractors, render_views, write_truth

#: The evaluation threshold: this fraction of the shape's longest canonical span (the paper's).
THRESHOLD_FACTOR = 0.1


#: The coarsest depth unit a recording may use (m): coarser, and the depth images quantise the
#: workspace into steps that move points by more than the sensor model's own precision.
COARSEST_DEPTH_SCALE = 0.001


#: What ``useek sim record --format`` writes: a frames folder, and/or a ROS 2 bag, and/or a
#: RealSense rig (one recording per camera and its calibration file) beside it.
RECORD_FORMATS = ("frames", "ros2-bag", "realsense")
#: The ROS 2 bag's folder inside a recorded scene folder.
BAG_FOLDER = "ros2_bag"
#: The RealSense rig's calibration file inside a recorded scene folder.
RIG_FILE = "realsense/rig.json"


def write_scene(folder: Path, frames: list, depth_scale: float, formats: tuple[str, ...]) -> None:
    """One recorded scene in each of ``formats`` (:data:`RECORD_FORMATS`)."""
    from useek.perception.frames import write_frames
    from useek.perception.ros2_bag import write_ros2_bag

    Path(folder).mkdir(parents=True, exist_ok=True)
    if "frames" in formats:
        write_frames(folder, frames, depth_scale)
    if "ros2-bag" in formats:
        write_ros2_bag(Path(folder) / BAG_FOLDER, frames, depth_scale=depth_scale)
    if "realsense" in formats:
        from useek.perception.realsense import write_rig

        write_rig(Path(folder) / Path(RIG_FILE).parent, frames, depth_scale)


def check_recording_folder(out: Path, overwrite: bool) -> list[Path]:
    """Whether ``out`` can take a recording: refused when it is a file, or when it already holds
    a recording (``scene_*`` or ``demo``) and ``overwrite`` is not set. Returns the old scene
    and demo folders (with ``overwrite``: to remove before writing, so that no stale scene is
    read with the new ones).

    Raises:
        ValueError: ``out`` (or a folder above it) is a file, or it holds a recording and
            ``overwrite`` is False.
    """
    out = Path(out)
    for folder in (out, *out.parents):
        if folder.exists() and not folder.is_dir():
            raise ValueError(f"{folder} is a file: a recording needs a folder")
    old = (sorted(out.glob("scene_*")) + ([out / "demo"] if (out / "demo").exists() else [])) if out.is_dir() else []
    if old and not overwrite:
        raise ValueError(f"{out} already holds a recording ({len(old)} scene and demo folders): choose another folder, or --overwrite to replace it")
    return old


def check_depth_scale(depth_scale: float, far: float) -> None:
    """A 16-bit depth unit that neither quantises coarser than :data:`COARSEST_DEPTH_SCALE` nor
    clips depths short of the cameras' far plane ``far`` (m).

    Raises:
        ValueError: the unit is outside that range (the message gives it).
    """
    finest = far / 65535.0
    if not (np.isfinite(depth_scale) and finest <= depth_scale <= COARSEST_DEPTH_SCALE):
        raise ValueError(
            f"depth scale {depth_scale} m per unit is outside {finest:.2e} .. {COARSEST_DEPTH_SCALE}: coarser than 1 mm quantises the workspace, "
            f"finer than {finest:.2e} clips depths beyond the cameras' far plane ({far} m) in a 16-bit image"
        )


def record_scenes(
    category: str, data_root: Path, out: Path, scenes: int, distractors: int = 2, seed: int = 0,
    camera: CameraSettings | None = None, depth_scale: float = 1e-4, masks: bool = True, rgb: bool = True, overwrite: bool = False,
    formats: tuple[str, ...] = ("frames",),
) -> list[Path]:
    """Write ``out/scene_XXXX`` (one per test instance, cycled) and ``out/demo``; returns the
    scene folders. Distractors are drawn from the other procedural categories under ``data_root``.
    A folder that holds a recording is refused unless ``overwrite`` (:func:`check_recording_folder`).
    ``formats`` (:data:`RECORD_FORMATS`): ``frames`` writes each scene's frames folder, ``ros2-bag``
    a ROS 2 bag (MCAP) of the same frames in ``scene_XXXX/ros2_bag`` (16UC1 depth in units of
    ``depth_scale``, which the demo file records as ``bag_depth_scale``; no masks), ``realsense``
    one RealSense recording per camera and the rig's calibration file in ``scene_XXXX/realsense``.

    Raises:
        ValueError: no task for the category, no test shapes, no other category for distractors,
            a depth scale out of range (:func:`check_depth_scale`) or a used or unusable folder.
    """
    from useek.data.categories import get_category
    from useek.data.keypointnet import load_category
    from useek.geometry.transforms import make_transform
    from useek.sim.episode import DEMO_POSITION
    from useek.sim.scene import Scene, lift_for, procedural_vertices
    from useek.sim.tasks import TASKS, demo_gripper_pose, task_spec

    import shutil

    cam = camera or CameraSettings()
    check_depth_scale(depth_scale, cam.far)
    if not formats or any(f not in RECORD_FORMATS for f in formats):
        raise ValueError(f"formats must be among {', '.join(RECORD_FORMATS)}, got {list(formats)}")
    stale = check_recording_folder(out, overwrite)
    task = task_spec(category)
    root, out = Path(data_root), Path(out)
    eval_ids = [int(i) for i in get_category(category).eval_semantic_ids]
    shapes = sorted(load_category(root, category, split="test").shapes, key=lambda s: s.model_id)
    demos = sorted(s.model_id for s in load_category(root, category, split="train", semantic_ids=None).shapes)
    if not shapes or not demos:
        raise ValueError(f"{root} has no {category} test/train shapes")
    others = [c for c in sorted(TASKS) if c != category and (root / "annotations" / f"{c}.json").is_file()]
    if distractors and not others:
        raise ValueError(f"{root} holds no other category to draw distractors from")
    rng = np.random.default_rng(seed)
    for folder in stale:  # every check passed: the old recording goes, the new one is written
        shutil.rmtree(folder) if folder.is_dir() else folder.unlink()
    folders = []
    with Scene(seed) as scene:
        V = procedural_vertices(root, category, demos[0])
        pose = make_transform(task.demo_rotation, np.asarray(DEMO_POSITION) + [0, 0, lift_for(V, task.demo_rotation, clearance=0.0)])
        demo = scene.add_procedural_object(root, category, demos[0], pose)
        truth = demo.world_keypoints(scene.client)
        views = render_views(scene.client, corner_cameras(), cam, rng, rgb=rgb, mask_body=demo.body if masks else None)
        write_scene(out / "demo", [v.frame for v in views], depth_scale, formats)
        gripper = demo_gripper_pose(task.grasps[0], truth, task.demo_rotation)
        (out / "demo" / "demo.json").write_text(json.dumps({
            "frames": "." if "frames" in formats else (BAG_FOLDER if "ros2-bag" in formats else RIG_FILE), **({"bag_depth_scale": depth_scale} if "ros2-bag" in formats else {}), "category": category, "model_id": demos[0], "grasp": task.grasps[0].name, "gripper_pose": gripper.tolist(),
            "keypoints": {str(k): v.tolist() for k, v in truth.items()}, "near": pose[:3, 3].tolist(),
        }, indent=1) + "\n")
        scene.release(demo)
        scene.client.removeBody(demo.body)
        for i in range(scenes):
            shape = shapes[i % len(shapes)]
            V = procedural_vertices(root, category, shape.model_id)
            R = task.initial_rotation(rng)
            pose = make_transform(R, task.initial_position(rng, lift_for(V, R, clearance=0.0)))
            obj = scene.add_procedural_object(root, category, shape.model_id, pose)
            extra = place_distractors(scene, root, others, distractors, rng, [footprint(V, pose)]) if distractors else []
            views = render_views(scene.client, corner_cameras(), cam, rng, rgb=rgb, mask_body=obj.body if masks else None)
            folder = out / f"scene_{i:04d}"
            write_scene(folder, [v.frame for v in views], depth_scale, formats)
            kp = obj.world_keypoints(scene.client)
            write_truth(folder, {
                "category": category, "model_id": shape.model_id, "object_pose": pose.tolist(), "near": pose[:3, 3].tolist(),
                "eval_ids": eval_ids, "keypoints": [kp[k].tolist() for k in eval_ids],
                "threshold": THRESHOLD_FACTOR * shape.canonical_span(),
                "distractors": [{"category": d.category, "model_id": d.model_id, "pose": d.pose(scene.client).tolist()} for d in extra],
                "pixels": {"object": int(sum((v.segmentation == obj.body).sum() for v in views))},
            })
            folders.append(folder)
            for body in [obj, *extra]:
                scene.release(body)
                scene.client.removeBody(body.body)
    return folders


def _cluster_quality(frames, cloud) -> tuple[float, float]:
    """Precision and recall of a scene-path cloud against the recorded masks."""
    from useek.perception.fusion import fuse_frames

    fused = fuse_frames(frames)
    labels = np.concatenate([f.mask.reshape(-1)[fused.pixel[fused.camera == i]] for i, f in enumerate(frames)])
    hit = int(labels[cloud.source].sum())
    return hit / max(1, len(cloud.source)), hit / max(1, int(labels.sum()))


def compare_keypoints(recorded: Path, model: str | None = None, n_points: int = 2048) -> list[dict[str, Any]]:
    """One row per recorded scene of ``recorded`` (``scene_*`` folders with masks): the pooled-mIoU
    counts of the detector's keypoints on the segmented cloud (masks), on the scene path's cloud
    with the cluster nearest the object's position, and with the largest cluster; the scene
    path's per-step counts and times, and its cluster's precision and recall against the masks.

    Raises:
        ValueError: no scene folders, or scenes without masks.
    """
    from useek.detector import Detector
    from useek.evaluation.metrics import iou_counts
    from useek.geometry.sampling import resample_cloud
    from useek.perception.frames import read_frames
    from useek.perception.segmentation import SceneError, SceneSettings, scene_to_cloud

    folders = sorted(Path(recorded).glob("scene_*"))
    if not folders:
        raise ValueError(f"{recorded} holds no scene_* folder (record some with `useek sim record`)")
    detector = None
    rows = []
    for folder in folders:
        truth = json.loads((folder / "truth.json").read_text())
        frames = read_frames(folder)
        if any(f.mask is None for f in frames):
            raise ValueError(f"{folder}: the comparison needs the object masks (record without --no-masks)")
        if detector is None:
            detector = Detector.load(model or truth["category"], category=truth["category"])
        gt, thr = np.asarray(truth["keypoints"]), float(truth["threshold"])
        row: dict[str, Any] = {"folder": folder.name, "model_id": truth["model_id"], "category": truth["category"]}
        clouds = {"segmented": scene_to_cloud(frames, use_masks=True)}
        for name, select in (("scene", "nearest"), ("scene-largest", "largest")):
            try:
                clouds[name] = scene_to_cloud(frames, SceneSettings(WORKSPACE_MIN, WORKSPACE_MAX, select=select, near=tuple(truth["near"])), use_masks=False)
            except SceneError as exc:
                row[f"{name}_failure"] = str(exc)
        for name, cloud in clouds.items():
            P = cloud.points
            start = time.perf_counter()
            P = P[resample_cloud(P, n_points)] if len(P) > n_points else P
            row[f"{name}_fps_s"] = time.perf_counter() - start
            n_gt, fn, fp = iou_counts(np.asarray(detector.detect(P).xyz), gt, thr)
            row[name] = {"n_gt": n_gt, "fn": fn, "fp": fp, "points": len(cloud.points)}
            if name != "segmented":
                if name == "scene":  # the largest-cluster cut differs only in its choice
                    row[name].update(cloud.report())
                row[name]["precision"], row[name]["recall"] = _cluster_quality(frames, cloud)
        rows.append(row)
    return rows


def _miou(rows: Sequence[dict[str, Any]], name: str) -> float:
    hit = total = 0
    for r in rows:
        c = r.get(name)
        if c is None:  # the scene path failed: every ground-truth keypoint missed
            total += r["segmented"]["n_gt"]
            continue
        hit += c["n_gt"] - c["fn"]
        total += c["n_gt"] + c["fp"]
    return hit / total if total else 0.0


def summarize_keypoints(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Pooled mIoU of each cloud, failures, cluster quality and the median per-step times."""
    scene = [r["scene"] for r in rows if "scene" in r]
    steps = ("fuse", "crop", "plane", "cluster", "select", "total")
    return {
        "scenes": len(rows),
        "miou_segmented": _miou(rows, "segmented"),
        "miou_scene": _miou(rows, "scene"),
        "miou_scene_largest": _miou(rows, "scene-largest"),
        "failures_scene": sum(1 for r in rows if "scene" not in r),
        "failures_scene_largest": sum(1 for r in rows if "scene-largest" not in r),
        "median_precision": float(np.median([s["precision"] for s in scene])) if scene else None,
        "median_recall": float(np.median([s["recall"] for s in scene])) if scene else None,
        "min_precision": float(np.min([s["precision"] for s in scene])) if scene else None,
        "median_seconds": {k: float(np.median([s["seconds"][k] for s in scene])) for k in steps} if scene else {},
        "max_total_seconds": float(np.max([s["seconds"]["total"] for s in scene])) if scene else None,
        "median_counts": {k: float(np.median([s["counts"][k] for s in scene])) for k in scene[0]["counts"]} if scene else {},
    }


def keypoints_table(results: dict[str, Any]) -> str:
    """Markdown of ``results.json`` of :func:`run_scene_keypoints`."""
    lines = [
        "# Keypoints from whole scenes (no mask) against segmented clouds",
        "",
        f"Command: `{results['command']}`  ",
        "Recorded simulated scenes (`useek sim record`): four 320x240 corner cameras, table visible, the object in the task's random",
        "initial pose, distractors of other categories on the table. segmented: the object's mask pixels; scene: workspace crop,",
        "RANSAC support plane, clusters, the cluster nearest where the object was put; scene (largest): the largest cluster.",
        "mIoU pooled per category at 0.1 x the longest canonical span; a failed cut counts every keypoint missed.",
        "",
        "| category | scenes | mIoU segmented | mIoU scene | difference | mIoU scene (largest) | cluster precision / recall (median) | min precision | failures |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for cat, s in results["categories"].items():
        lines.append(
            f"| {cat} | {s['scenes']} | {100 * s['miou_segmented']:.1f} | {100 * s['miou_scene']:.1f} | {100 * (s['miou_scene'] - s['miou_segmented']):+.1f} | "
            f"{100 * s['miou_scene_largest']:.1f} | {s['median_precision']:.3f} / {s['median_recall']:.3f} | {s['min_precision']:.3f} | {s['failures_scene']} (largest {s['failures_scene_largest']}) |"
        )
    lines += ["", "Scene to cloud, median seconds per step (one thread) and median points after each step:", "",
              "| category | fuse | crop | plane | cluster | select | total | max total | points fused / cropped / off plane / clustered / object |",
              "|---|---|---|---|---|---|---|---|---|"]
    for cat, s in results["categories"].items():
        t, c = s["median_seconds"], s["median_counts"]
        lines.append(
            f"| {cat} | {t['fuse']:.3f} | {t['crop']:.3f} | {t['plane']:.3f} | {t['cluster']:.3f} | {t['select']:.4f} | {t['total']:.3f} | {s['max_total_seconds']:.3f} | "
            + " / ".join(f"{c[k]:.0f}" for k in ("fused", "cropped", "off_plane", "clustered", "object")) + " |"
        )
    return "\n".join(lines) + "\n"


def run_scene_keypoints(recorded: dict[str, Path], out: Path, models: dict[str, str] | None = None, command: str = "useek sim scene-keypoints") -> dict[str, Any]:
    """:func:`compare_keypoints` per category (``recorded``: category -> folder); writes
    ``rows.jsonl``, ``results.json`` and ``table.md`` under ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from useek.provenance import provenance

    results: dict[str, Any] = {"command": command, **provenance(), "categories": {}}
    with open(out / "rows.jsonl", "w") as sink:
        for category, folder in recorded.items():
            rows = compare_keypoints(folder, (models or {}).get(category))
            for r in rows:
                sink.write(json.dumps(r) + "\n")
            results["categories"][category] = summarize_keypoints(rows)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "table.md").write_text(keypoints_table(results))
    return results


__all__ = ["BAG_FOLDER", "RECORD_FORMATS", "RIG_FILE", "THRESHOLD_FACTOR", "write_scene", "compare_keypoints", "keypoints_table", "record_scenes", "run_scene_keypoints", "summarize_keypoints"]
