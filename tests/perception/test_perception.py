"""The real-camera path: recorded frames, fusion, support plane, clusters, errors, `useek grasp`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from useek.perception import CameraFrame, FramesError, Intrinsics, SceneSettings, fuse_frames, read_frames, scene_to_cloud, write_frames
from useek.perception.segmentation import SceneError

#: A camera 1 m above the world origin looking straight down (OpenCV axes: z forward = world -z).
DOWN = np.array([[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, 1.0], [0, 0, 0, 1.0]])
SMALL = Intrinsics(60.0, 60.0, 31.5, 23.5, 64, 48)


def _table_only_frame() -> CameraFrame:
    return CameraFrame("top", np.full((48, 64), 1.0), SMALL, DOWN)


def test_unprojection_of_a_plane_seen_from_above():
    fused = fuse_frames([_table_only_frame()])
    assert fused.points.shape == (48 * 64, 3)
    assert np.abs(fused.points[:, 2]).max() < 1e-12
    # the principal point looks straight down at the origin; u grows along world x, v along -y
    x = (np.arange(64) - 31.5) / 60.0
    assert np.allclose(fused.points[:64, 0], x) and np.allclose(fused.points[:64, 1], 23.5 / 60.0)


def _write_camera(tmp_path, meta_edit=None, depth=None):
    write_frames(tmp_path, [_table_only_frame()])
    path = tmp_path / "top.json"
    meta = json.loads(path.read_text())
    if meta_edit:
        meta_edit(meta)
    path.write_text(json.dumps(meta))
    if depth is not None:
        from PIL import Image

        Image.fromarray(depth).save(tmp_path / "top_depth.png")
    return path


def test_frames_round_trip_through_files(tmp_path):
    _write_camera(tmp_path)
    (tmp_path / "notes.json").write_text('{"not": "a camera"}')
    (back,) = read_frames(tmp_path)
    assert back.name == "top" and back.intrinsics == SMALL
    assert np.allclose(back.depth, 1.0) and np.array_equal(back.world_T_camera, DOWN)


def test_refuses_depth_png_of_the_wrong_bit_depth(tmp_path):
    _write_camera(tmp_path, depth=np.full((48, 64), 100, dtype=np.uint8))
    with pytest.raises(FramesError, match="16-bit"):
        read_frames(tmp_path)


def test_refuses_intrinsics_without_fx(tmp_path):
    _write_camera(tmp_path, lambda m: m["intrinsics"].pop("fx"))
    with pytest.raises(FramesError, match="intrinsics lack fx"):
        read_frames(tmp_path)


def test_refuses_extrinsics_that_are_not_rigid(tmp_path):
    def scaled(meta):
        meta["world_T_camera"][0][0] = 2.0

    _write_camera(tmp_path, scaled)
    with pytest.raises(FramesError, match="not rigid"):
        read_frames(tmp_path)
    with pytest.raises(FramesError, match="not rigid"):
        CameraFrame("x", np.ones((48, 64)), SMALL, np.diag([1.0, 1.0, -1.0, 1.0]))  # a reflection


def test_refuses_an_empty_crop_and_a_scene_of_only_the_table():
    with pytest.raises(SceneError, match="holds none"):
        scene_to_cloud([_table_only_frame()], SceneSettings(box_min=(5, 5, 5), box_max=(6, 6, 6)))
    with pytest.raises(SceneError, match="only cluster is the table"):
        scene_to_cloud([_table_only_frame()], SceneSettings(box_min=(-2, -2, -0.1), box_max=(2, 2, 1)))


def test_points_in_the_plane_band_and_below_the_plane_are_not_the_object():
    """The table (within the band) and whatever lies below it (away from the cameras: depth
    noise, a shelf under a glass top) go; only the box above the table is left."""
    depth = np.full((48, 64), 1.0)
    depth[5:15, 5:20] = 0.9  # a box top 10 cm above the table
    depth[30:42, 40:60] = 1.03  # a patch 3 cm below the table's plane
    depth[20:22, 30:33] = 1.002  # the table's band (2 mm off the plane)
    coarse = SceneSettings(box_min=(-2, -2, -0.1), box_max=(2, 2, 1), voxel=0.02, cluster_distance=0.03)  # pixels 1.5 cm apart
    cloud = scene_to_cloud([CameraFrame("top", depth, SMALL, DOWN)], coarse)
    assert cloud.plane is not None and len(cloud.cluster_sizes) == 1
    assert cloud.points.shape[0] == 150 and np.allclose(cloud.points[:, 2], 0.1, atol=1e-6)


def test_a_mask_is_used_instead_of_segmenting():
    frame = _table_only_frame()
    frame.mask = np.zeros((48, 64), dtype=bool)
    frame.mask[10:20, 10:30] = True
    cloud = scene_to_cloud([frame])
    assert cloud.used_masks and cloud.points.shape == (200, 3) and cloud.counts == {"fused": 200, "object": 200}
    with pytest.raises(SceneError, match="only cluster is the table"):
        scene_to_cloud([frame], SceneSettings(box_min=(-2, -2, -0.1), box_max=(2, 2, 1)), use_masks=False)


# ---- simulated scenes -------------------------------------------------------------------------

pybullet = pytest.importorskip("pybullet")


def _box(scene, half, position):
    import pybullet as pb

    shape = scene.client.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
    visual = scene.client.createVisualShape(pb.GEOM_BOX, halfExtents=half)
    return scene.client.createMultiBody(0, shape, visual, basePosition=position)


def test_recorded_scene_fuses_to_the_simulators_unprojection(tmp_path):
    from useek.sim.cameras import CameraSettings, corner_cameras, unproject
    from useek.sim.recording import depth_buffer, render_views
    from useek.sim.scene import Scene

    with Scene() as scene:
        body = _box(scene, [0.05, 0.04, 0.03], [0.5, 0.0, 0.1])
        views = render_views(scene.client, corner_cameras(), CameraSettings(width=96, height=72), mask_body=body, rgb=True)
    write_frames(tmp_path, [v.frame for v in views], depth_scale=1e-4)
    back = read_frames(tmp_path)
    fused = fuse_frames(back)
    for i, (v, f) in enumerate(zip(views, back)):
        valid = f.depth > 0
        # the simulator's unprojection of the recorded depth (as a depth buffer) is the fused cloud
        sim = unproject(depth_buffer(f.depth, v.proj), valid, v.view, v.proj)
        assert np.abs(fused.points[fused.camera == i] - sim).max() < 1e-6
        # and the recording is the rendered buffer up to its depth quantisation (1e-4 m)
        raw = unproject(depth_buffer(v.frame.depth, v.proj), valid, v.view, v.proj)
        assert np.abs(fused.points[fused.camera == i] - raw).max() < 2e-4
        assert f.rgb is not None and f.rgb.shape == (72, 96, 3) and np.array_equal(f.mask, v.segmentation == body)
    # the masked (segmented) cloud is the object's surface
    obj = scene_to_cloud(back).points
    assert obj.shape[0] > 100 and (np.abs(obj - [0.5, 0.0, 0.1]) <= np.array([0.05, 0.04, 0.03]) + 3e-4).all()


def test_plane_removal_and_clustering_isolate_a_box_from_the_table_and_a_distractor():
    from useek.sim.cameras import CameraSettings, corner_cameras
    from useek.sim.recording import render_views
    from useek.sim.scene import Scene

    with Scene() as scene:
        box = _box(scene, [0.06, 0.05, 0.04], [0.5, -0.1, 0.04])  # standing on the table
        other = _box(scene, [0.03, 0.03, 0.03], [0.55, 0.2, 0.03])
        views = render_views(scene.client, corner_cameras(), CameraSettings(width=160, height=120))
    frames = [v.frame for v in views]
    labels = np.concatenate([v.segmentation.reshape(-1)[fuse_frames(frames).pixel[fuse_frames(frames).camera == i]] for i, v in enumerate(views)])
    largest = scene_to_cloud(frames)
    assert largest.plane is not None and abs(largest.plane[0][2]) > 0.999 and abs(largest.plane[1]) < 1e-3
    assert len(largest.cluster_sizes) == 2 and set(largest.counts) == {"fused", "cropped", "off_plane", "clustered", "object"}
    chosen = labels[largest.source]
    assert (chosen == box).mean() > 0.99 and (chosen == box).sum() > 0.97 * (labels == box).sum() - (np.abs(largest.fused[labels == box][:, 2]) <= 0.004).sum()
    nearest = scene_to_cloud(frames, SceneSettings(select="nearest", near=(0.55, 0.2, 0.03)))
    assert (labels[nearest.source] == other).all()
    assert largest.counts["fused"] > largest.counts["cropped"] > largest.counts["off_plane"] >= largest.counts["clustered"] > largest.counts["object"]


@pytest.fixture(scope="module")
def scene_data(tmp_path_factory):
    from useek.data.synthetic.dataset import generate_dataset

    root = tmp_path_factory.mktemp("scene_data")
    generate_dataset("airplane", 12, root, seed=3, workers=1, progress=False)
    generate_dataset("knife", 12, root, seed=4, workers=1, progress=False)
    return root


def test_recorded_scene_with_a_distractor_gives_a_grasp(scene_data, tmp_path):
    from typer.testing import CliRunner

    from useek.cli import app
    from useek.geometry.validation import as_transform

    runner = CliRunner()
    rec = tmp_path / "rec"
    res = runner.invoke(app, ["sim", "record", str(rec), "--category", "airplane", "--scenes", "1", "--distractors", "1", "--data", str(scene_data)])
    assert res.exit_code == 0, res.output
    truth = json.loads((rec / "scene_0000" / "truth.json").read_text())
    assert truth["distractors"][0]["category"] == "knife"
    near = ",".join(str(v) for v in truth["near"])
    out, html = tmp_path / "grasp.json", tmp_path / "grasp.html"
    args = ["grasp", str(rec / "scene_0000"), "--model", "airplane", "--rule", "airplane", "--demo", str(rec / "demo" / "demo.json")]
    res = runner.invoke(app, [*args, "--no-masks", "--near", near, "--out", str(out), "--html", str(html)])
    assert res.exit_code == 0, res.output
    payload = json.loads(out.read_text())
    as_transform(payload["pick_pose"])
    from scipy.spatial.transform import Rotation

    ros = payload["pick_pose_ros"]  # the same pose, ROS-style, ready for a geometry_msgs/PoseStamped
    assert ros["frame_id"] == "world" and np.allclose(ros["position"], np.asarray(payload["pick_pose"])[:3, 3])
    assert np.allclose(Rotation.from_quat(ros["orientation_xyzw"]).as_matrix(), np.asarray(payload["pick_pose"])[:3, :3], atol=1e-9)
    assert set(payload["scene"]["counts"]) == {"fused", "cropped", "off_plane", "clustered", "object"}
    assert np.linalg.norm(np.asarray(payload["pick_pose"])[:3, 3] - truth["near"]) < 0.2
    assert 10_000 < html.stat().st_size < 1_000_000  # thinned clouds, plotly.js from its CDN
    # the masks, when used, give the same object and the same pick: the cut found the object, not the table
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "masked.json")])
    masked = json.loads((tmp_path / "masked.json").read_text())
    assert res.exit_code == 0 and masked["scene"]["used_masks"]
    position = np.linalg.norm(np.asarray(payload["pick_pose"])[:3, 3] - np.asarray(masked["pick_pose"])[:3, 3])
    # the pick's position only: with --no-masks the demo is cut without masks too, and a demo cloud a
    # few points different can name the student's two symmetric wingtip channels the other way round
    assert position < 0.03, position
    assert abs(payload["scene"]["counts"]["object"] - masked["scene"]["counts"]["object"]) <= 0.1 * masked["scene"]["counts"]["object"]
    res = runner.invoke(app, [*args, "--no-masks", "--box-min", "5,5,5", "--box-max", "6,6,6"])
    assert res.exit_code == 2 and "holds none" in res.output


def test_episode_with_scene_perception(scene_data, tmp_path):
    from useek.sim.episode import run_episode
    from useek.sim.runner import plan_episodes

    (cfg,) = plan_episodes("airplane", "useek", scene_data, 1, seed=0, perception="scene")
    result = run_episode(cfg)
    assert result.failure is None or not result.failure.startswith(("error", "perception")), result.failure
    # the student saw the object, not the table: its transferred grasp is near the ground-truth one
    assert result.pick_offset_m is not None and result.pick_offset_m < 0.04 and result.pick_offset_rad < 0.3, (result.pick_offset_m, result.pick_offset_rad)
    with pytest.raises(ValueError, match="perception must be one of"):
        plan_episodes("airplane", "oracle", scene_data, 1, perception="mask")


def test_keypoint_summary_counts_a_failed_cut_as_all_missed():
    from useek.sim.scene_keypoints import summarize_keypoints

    report = {"counts": {"fused": 10, "cropped": 9, "off_plane": 5, "clustered": 5, "object": 4}, "precision": 1.0, "recall": 0.9,
              "seconds": {k: 0.01 for k in ("fuse", "crop", "plane", "cluster", "select", "total")}}
    ok = {"folder": "scene_0000", "segmented": {"n_gt": 4, "fn": 0, "fp": 0}, "scene": {"n_gt": 4, "fn": 1, "fp": 1, **report},
          "scene-largest": {"n_gt": 4, "fn": 0, "fp": 0}}
    failed = {"folder": "scene_0001", "segmented": {"n_gt": 4, "fn": 0, "fp": 0}, "scene_failure": "no object", "scene-largest_failure": "no object"}
    s = summarize_keypoints([ok, failed])
    assert s["miou_segmented"] == 1.0 and s["miou_scene"] == 3 / 9 and s["miou_scene_largest"] == 4 / 8
    assert s["failures_scene"] == 1 and s["median_counts"]["object"] == 4
