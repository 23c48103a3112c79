"""The robot self-filter and the held object's cloud, from recorded frames and a joint state with
no simulator running: every point of the rendered arm and hand goes, an object touching the
fingers stays."""

import numpy as np
import pytest

pytest.importorskip("pybullet")

HALF = 0.025  # the held box's half side (m): the fingers close on it


@pytest.fixture(scope="module")
def held_recording(tmp_path_factory):
    """Frames of the Panda holding a 5 cm box between its fingers (four cameras aimed at it, no
    masks), the joint state, and each pixel's body id (ground truth), written to disk; the
    simulator is closed before any test reads them."""
    import pybullet as pb

    from useek.perception.frames import write_frames
    from useek.robot.state import write_joint_state
    from useek.sim.cameras import CameraSettings, hand_cameras
    from useek.sim.panda import Panda
    from useek.sim.recording import render_views
    from useek.sim.scene import Scene, pose_to_pybullet

    folder = tmp_path_factory.mktemp("held")
    with Scene() as scene:
        panda = Panda(scene)
        q = np.array([0.2, 0.3, -0.1, -1.9, 0.05, 2.2, 0.6])
        panda.reset(q, HALF)  # each finger HALF from the centre: touching the box's faces
        hand = panda.ee_pose()
        c = scene.client
        box = c.createMultiBody(0.1, c.createCollisionShape(pb.GEOM_BOX, halfExtents=[HALF] * 3), c.createVisualShape(pb.GEOM_BOX, halfExtents=[HALF] * 3))
        c.resetBasePositionAndOrientation(box, *pose_to_pybullet(hand))
        views = render_views(c, hand_cameras(hand[:3, 3], 0.5), CameraSettings())
        write_frames(folder / "frames", [v.frame for v in views], depth_scale=1e-4)
        write_joint_state(folder / "joint_state.json", panda.joint_state())
        np.save(folder / "bodies.npy", np.stack([v.segmentation for v in views]))
        ids = {"robot": panda.body, "box": box, "table": scene.table}
    return folder, ids, hand


def _labels(frames, bodies):
    from useek.perception.fusion import fuse_frames

    fused = fuse_frames(frames)
    return fused, np.concatenate([bodies[i].reshape(-1)[fused.pixel[fused.camera == i]] for i in range(len(frames))])


def test_the_self_filter_removes_every_rendered_robot_point(held_recording):
    from useek.perception.frames import read_frames
    from useek.perception.self_filter import robot_points
    from useek.robot.panda import panda_model
    from useek.robot.state import read_joint_state

    folder, ids, _ = held_recording
    model = panda_model()
    frames = read_frames(folder / "frames")
    fused, label = _labels(frames, np.load(folder / "bodies.npy"))
    state = read_joint_state(folder / "joint_state.json", model)
    on_robot = robot_points(fused.points, model, state.positions)
    robot = label == ids["robot"]
    assert robot.sum() > 1000  # the arm and hand are in view
    assert on_robot[robot].all()  # every point of the rendered arm and hand is removed
    assert on_robot[label == ids["box"]].mean() < 0.25  # the held 5 cm box mostly stays (the margin takes the rim by the fingers)
    no_margin = robot_points(fused.points, model, state.positions, margin=0.0)
    assert not no_margin[robot].all()  # control: the visual meshes reach past the bare collision hulls


def test_the_held_object_is_cut_from_frames_and_a_joint_state(held_recording):
    from useek.perception.frames import read_frames
    from useek.perception.in_hand import held_object_cloud
    from useek.robot.panda import GRASP_LINK, panda_model
    from useek.robot.state import read_joint_state

    folder, ids, hand = held_recording
    model = panda_model()
    frames = read_frames(folder / "frames")
    fused, label = _labels(frames, np.load(folder / "bodies.npy"))
    held, hand_fk = held_object_cloud(frames, model, read_joint_state(folder / "joint_state.json", model), GRASP_LINK, use_masks=False)
    np.testing.assert_allclose(hand_fk, hand, atol=1e-6)
    from scipy.spatial import cKDTree

    picked = label[cKDTree(fused.points).query(np.asarray(held.points, dtype=np.float64))[1]]
    assert (picked == ids["box"]).all()  # nothing of the robot or the table
    assert len(held.points) >= 0.8 * (label == ids["box"]).sum()  # and most of the box
    assert held.counts["off_robot"] < held.counts["cropped"]
    unfiltered, _ = held_object_cloud(frames, model, read_joint_state(folder / "joint_state.json", model), GRASP_LINK, use_masks=False, filter_robot=False)
    picked = label[cKDTree(fused.points).query(np.asarray(unfiltered.points, dtype=np.float64))[1]]
    assert (picked == ids["robot"]).any()  # negative control: without the filter the fingers join the object's cluster
