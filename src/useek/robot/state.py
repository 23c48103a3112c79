"""Joint state files: what a robot reports of its joints at the moment frames were taken.

A joint state file (JSON) holds::

    {"joints": {"panda_joint1": 0.0, ..., "panda_finger_joint1": 0.02},   # radians / metres
     "base": [[4 x 4]]}                                                   # optional world_T_base

``joints`` may instead be a list of the robot's movable joint positions in URDF order (for the
Panda: 7 arm joints, then the finger). The ``base`` defaults to the world origin.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from useek.robot.urdf import RobotModel, check_joint_state


@dataclass(frozen=True)
class JointState:
    """Joint positions by name, and the robot base's pose in the world."""

    positions: dict[str, float]
    base: np.ndarray

    def to_dict(self) -> dict[str, object]:
        return {"joints": dict(self.positions), "base": np.asarray(self.base).tolist()}


def joint_state_from(data: object, model: RobotModel, source: str = "joint state") -> JointState:
    """A :class:`JointState` from parsed JSON (see the module docstring), checked against ``model``.

    Raises:
        ValueError: a malformed state, naming ``source`` and the problem.
    """
    from useek.geometry.validation import as_transform

    if not isinstance(data, dict) or "joints" not in data:
        raise ValueError(f"{source}: expected an object with 'joints' (and optionally 'base')")
    unknown = set(data) - {"joints", "base"}
    if unknown:
        raise ValueError(f"{source}: unknown keys {sorted(unknown)}; known: joints, base")
    joints = data["joints"]
    if isinstance(joints, list):
        names = model.movable_joints
        if len(joints) != len(names):
            raise ValueError(f"{source}: 'joints' lists {len(joints)} values; robot {model.name!r} has {len(names)} movable joints ({', '.join(names)})")
        joints = dict(zip(names, joints))
    if not isinstance(joints, dict):
        raise ValueError(f"{source}: 'joints' must be an object name -> position or a list of positions, got {type(joints).__name__}")
    try:
        positions = check_joint_state(model, joints)
        base = np.eye(4) if data.get("base") is None else as_transform(data["base"], name="base")
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    return JointState(positions, base)


def read_joint_state(path: str | Path, model: RobotModel) -> JointState:
    """The joint state file ``path`` (see the module docstring).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not JSON, or a malformed state (named).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"joint state file not found: {path}")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable JSON joint state ({exc})") from None
    return joint_state_from(data, model, str(path))


def write_joint_state(path: str | Path, state: JointState) -> Path:
    """Write ``state`` as a joint state file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(state.to_dict(), indent=1) + "\n")
    return path


__all__ = ["JointState", "joint_state_from", "read_joint_state", "write_joint_state"]
