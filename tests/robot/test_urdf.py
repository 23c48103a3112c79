"""URDF kinematics without a simulator: forward kinematics, collision hulls, joint state files and
the errors a malformed robot or state gets."""

import json

import numpy as np
import pytest

from useek.robot.state import joint_state_from, read_joint_state
from useek.robot.urdf import URDFError, axis_rotation, load_urdf, rpy_matrix

ARM = """<robot name="toy">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <link name="upper"><collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.03" length="0.5"/></geometry></collision></link>
  <link name="slider"><collision><geometry><sphere radius="0.02"/></geometry></collision></link>
  <link name="twin"/>
  <link name="tool"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2"/></joint>
  <joint name="slide" type="prismatic"><parent link="upper"/><child link="slider"/><origin xyz="0 0 0.5"/><axis xyz="0 0 1"/></joint>
  <joint name="slide_twin" type="prismatic"><parent link="upper"/><child link="twin"/><origin xyz="0 0 0.5"/><axis xyz="0 0 -1"/>
    <mimic joint="slide" multiplier="2" offset="0.01"/></joint>
  <joint name="tool_mount" type="fixed"><parent link="slider"/><child link="tool"/><origin xyz="0.1 0 0" rpy="0 0 1.5707963267948966"/></joint>
</robot>
"""


@pytest.fixture()
def toy(tmp_path):
    path = tmp_path / "toy.urdf"
    path.write_text(ARM)
    return load_urdf(path)


def test_forward_kinematics_of_a_toy_arm_by_hand(toy):
    assert toy.root == "base" and toy.movable_joints == ("shoulder", "slide")
    q = 0.4
    poses = toy.link_poses({"shoulder": q, "slide": 0.05})
    Ry = np.array([[np.cos(q), 0, np.sin(q)], [0, 1, 0], [-np.sin(q), 0, np.cos(q)]])
    np.testing.assert_allclose(poses["upper"][:3, :3], Ry, atol=1e-12)
    np.testing.assert_allclose(poses["slider"][:3, 3], [0, 0, 0.1] + Ry @ [0, 0, 0.55], atol=1e-12)
    np.testing.assert_allclose(poses["twin"][:3, 3], [0, 0, 0.1] + Ry @ [0, 0, 0.5 - (2 * 0.05 + 0.01)], atol=1e-12)  # the mimic follows
    np.testing.assert_allclose(poses["tool"][:3, 3], poses["slider"][:3, 3] + Ry @ [0.1, 0, 0], atol=1e-12)
    measured = toy.link_poses({"shoulder": q, "slide": 0.05, "slide_twin": 0.0})  # a measured mimic joint keeps its value
    np.testing.assert_allclose(measured["twin"][:3, 3], poses["upper"][:3, 3] + Ry @ [0, 0, 0.5], atol=1e-12)
    base = np.eye(4)
    base[:3, 3] = [1.0, 2.0, 3.0]
    np.testing.assert_allclose(toy.link_pose("tool", {"shoulder": q, "slide": 0.05}, base)[:3, 3], poses["tool"][:3, 3] + [1, 2, 3], atol=1e-12)


def test_collision_hulls_of_primitives(toy):
    by_link = {p.link: p for p in toy.parts}
    assert set(by_link) == {"base", "upper", "slider"}
    box = by_link["base"]
    inside = (np.array([[0.09, 0.0, 0.0]]) @ box.normals.T + box.offsets).max()
    outside = (np.array([[0.11, 0.0, 0.0]]) @ box.normals.T + box.offsets).max()
    assert inside < 0 < outside and outside == pytest.approx(0.01)


def test_rotation_helpers_are_rotations():
    R = rpy_matrix(0.1, -0.7, 2.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    from scipy.spatial.transform import Rotation

    np.testing.assert_allclose(R, Rotation.from_euler("xyz", [0.1, -0.7, 2.0]).as_matrix(), atol=1e-12)  # URDF: fixed axes x, y, z
    np.testing.assert_allclose(axis_rotation(np.array([0, 0, 1.0]), np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("</robot>", ""), "not valid XML"),
        (lambda t: t.replace('type="prismatic"><parent link="upper"/><child link="slider"/>', 'type="planar"><parent link="upper"/><child link="slider"/>'), "unsupported type 'planar'"),
        (lambda t: t.replace('<mimic joint="slide"', '<mimic joint="nope"'), "mimics unknown joint 'nope'"),
        (lambda t: t.replace('<link name="tool"/>', '<link name="tool"/><link name="stray"/>'), "do not form one tree"),
        (lambda t: t.replace('<sphere radius="0.02"/>', '<mesh filename="package://toy/meshes/missing.obj"/>'), "missing.obj' not found"),
        (lambda t: t.replace('<axis xyz="0 1 0"/>', '<axis xyz="0 nan"/>'), "expected 3 finite numbers"),
    ],
)
def test_malformed_urdf_is_refused_naming_the_problem(tmp_path, edit, message):
    path = tmp_path / "bad.urdf"
    path.write_text(edit(ARM))
    with pytest.raises(URDFError, match=message):
        load_urdf(path)
    with pytest.raises(FileNotFoundError, match="URDF file not found"):
        load_urdf(tmp_path / "absent.urdf")


def test_bad_joint_states_are_refused(toy, tmp_path):
    with pytest.raises(ValueError, match="lacks joints \\['slide'\\]"):
        toy.link_poses({"shoulder": 0.0})
    with pytest.raises(ValueError, match="lacks: \\['elbow'\\]"):
        toy.link_poses({"shoulder": 0.0, "slide": 0.0, "elbow": 1.0})
    with pytest.raises(ValueError, match="finite number"):
        toy.link_poses({"shoulder": float("nan"), "slide": 0.0})
    with pytest.raises(ValueError, match="has no link 'hand'"):
        toy.link_pose("hand", {"shoulder": 0.0, "slide": 0.0})
    state = joint_state_from({"joints": [0.3, 0.02]}, toy)
    assert state.positions == {"shoulder": 0.3, "slide": 0.02} and np.allclose(state.base, np.eye(4))
    with pytest.raises(ValueError, match="lists 3 values; robot 'toy' has 2 movable joints"):
        joint_state_from({"joints": [0.3, 0.02, 1.0]}, toy, "s.json")
    with pytest.raises(ValueError, match="unknown keys \\['speed'\\]"):
        joint_state_from({"joints": [0.3, 0.02], "speed": 1}, toy)
    with pytest.raises(ValueError, match="base"):
        joint_state_from({"joints": [0.3, 0.02], "base": [[1, 0], [0, 1]]}, toy)
    bad = tmp_path / "state.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a readable JSON joint state"):
        read_joint_state(bad, toy)
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"joints": {"shoulder": 0.1, "slide": 0.0}}))
    assert read_joint_state(good, toy).positions["shoulder"] == 0.1


def test_panda_forward_kinematics_matches_pybullet():
    """The URDF model of the simulator's Panda puts every link where PyBullet does."""
    pytest.importorskip("pybullet")
    from useek.robot.panda import panda_joint_state, panda_model
    from useek.sim.panda import ARM_JOINTS, Panda
    from useek.sim.scene import Scene, pose_from_pybullet

    model = panda_model()
    rng = np.random.default_rng(0)
    with Scene() as scene:
        panda = Panda(scene)
        names = {scene.client.getJointInfo(panda.body, j)[12].decode(): j for j in range(scene.client.getNumJoints(panda.body))}
        for _ in range(5):
            q = rng.uniform(panda.lower, panda.upper)
            panda.reset(q, 0.03)
            poses = model.link_poses(panda_joint_state(q, 0.03))
            for link, index in names.items():
                state = scene.client.getLinkState(panda.body, index, computeForwardKinematics=True)
                np.testing.assert_allclose(poses[link], pose_from_pybullet(state[4], state[5]), atol=1e-6, err_msg=link)
            assert panda.joint_state().positions == pytest.approx(panda_joint_state(q, 0.03), abs=1e-9)
    assert len(ARM_JOINTS) == 7
