"""The Franka Panda of ``pybullet_data`` (the simulator's robot) as a :class:`RobotModel`: its
URDF, the grasp frame and the names of its joints.

The grasp frame is the ``panda_grasptarget`` link: its z axis is the approach direction and the
fingers close along its y axis (as :mod:`useek.sim.panda` uses it).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from useek.robot.urdf import RobotModel, load_urdf

#: The link whose pose is "the hand" in every pose the package computes.
GRASP_LINK = "panda_grasptarget"
ARM_JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINT_NAMES = ("panda_finger_joint1", "panda_finger_joint2")


def panda_urdf() -> Path:
    """The Panda URDF shipped with ``pybullet_data`` (installed with ``useek[sim]``).

    Raises:
        FileNotFoundError: pybullet_data is not installed (pass your robot's URDF instead).
    """
    try:
        import pybullet_data
    except ImportError:
        raise FileNotFoundError("the default Panda URDF comes with pybullet (pip install 'useek[sim]'); or pass your robot's URDF") from None
    return Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"


def panda_model() -> RobotModel:
    """The Panda as a :class:`RobotModel`."""
    return load_urdf(panda_urdf())


def panda_joint_state(arm: Sequence[float], fingers: float = 0.0) -> dict[str, float]:
    """A Panda joint state from its 7 arm joints and the finger opening (each finger, m).

    Raises:
        ValueError: not 7 arm values.
    """
    if len(arm) != len(ARM_JOINT_NAMES):
        raise ValueError(f"the Panda has {len(ARM_JOINT_NAMES)} arm joints, got {len(arm)} values")
    return {**{n: float(q) for n, q in zip(ARM_JOINT_NAMES, arm)}, **{n: float(fingers) for n in FINGER_JOINT_NAMES}}


__all__ = ["ARM_JOINT_NAMES", "FINGER_JOINT_NAMES", "GRASP_LINK", "panda_joint_state", "panda_model", "panda_urdf"]
