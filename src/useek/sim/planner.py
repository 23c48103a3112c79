"""RRT-Connect between joint configurations, with shortcut smoothing.

Pure numpy: the simulator enters only through the ``is_free(q) -> bool`` callable, so the
planner is tested on toy problems. Edges are checked at a fixed joint-space resolution.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

StateCheck = Callable[[np.ndarray], bool]


class PlanningError(RuntimeError):
    """No collision-free path was found (or the start or goal is in collision)."""


@dataclass(frozen=True)
class PlannerSettings:
    """RRT-Connect parameters.

    Attributes:
        step: the largest joint-space step (radians, max norm) of a tree extension.
        resolution: joint-space spacing of the collision checks along an edge.
        max_iterations: tree extensions before giving up.
        shortcut_rounds: random shortcut attempts on the found path.
        seed: random seed (planning is deterministic for a seed).
    """

    step: float = 0.3
    resolution: float = 0.05
    max_iterations: int = 2000
    shortcut_rounds: int = 60
    seed: int = 0


def edge_is_free(a: np.ndarray, b: np.ndarray, is_free: StateCheck, resolution: float) -> bool:
    """Every configuration on the straight segment a -> b, at ``resolution``, is free."""
    n = max(1, int(np.ceil(np.abs(b - a).max() / resolution)))
    return all(is_free(a + (b - a) * (i / n)) for i in range(1, n + 1))


class _Tree:
    def __init__(self, root: np.ndarray) -> None:
        self.nodes = [root]
        self.parent = [-1]

    def nearest(self, q: np.ndarray) -> int:
        return int(np.argmin(np.abs(np.asarray(self.nodes) - q).max(axis=1)))

    def add(self, q: np.ndarray, parent: int) -> int:
        self.nodes.append(q)
        self.parent.append(parent)
        return len(self.nodes) - 1

    def path_to_root(self, i: int) -> list[np.ndarray]:
        out = []
        while i >= 0:
            out.append(self.nodes[i])
            i = self.parent[i]
        return out


def _extend(tree: _Tree, q: np.ndarray, is_free: StateCheck, s: PlannerSettings) -> tuple[str, int]:
    """One step from the nearest node toward ``q``: ``reached``, ``advanced`` or ``trapped``."""
    i = tree.nearest(q)
    near = tree.nodes[i]
    delta = q - near
    dist = np.abs(delta).max()
    new = q if dist <= s.step else near + delta * (s.step / dist)
    if not edge_is_free(near, new, is_free, s.resolution):
        return "trapped", i
    j = tree.add(new, i)
    return ("reached" if dist <= s.step else "advanced"), j


def _connect(tree: _Tree, q: np.ndarray, is_free: StateCheck, s: PlannerSettings) -> tuple[str, int]:
    while True:
        status, j = _extend(tree, q, is_free, s)
        if status != "advanced":
            return status, j


def shortcut(path: list[np.ndarray], is_free: StateCheck, s: PlannerSettings, rng: np.random.Generator) -> list[np.ndarray]:
    """Randomly replace sub-paths by straight free edges."""
    path = list(path)
    for _ in range(s.shortcut_rounds):
        if len(path) <= 2:
            break
        i, j = sorted(rng.choice(len(path), size=2, replace=False))
        if j - i < 2:
            continue
        if edge_is_free(path[i], path[j], is_free, s.resolution):
            path = path[: i + 1] + path[j:]
    return path


def rrt_connect(
    start: Sequence[float],
    goal: Sequence[float],
    is_free: StateCheck,
    lower: Sequence[float],
    upper: Sequence[float],
    settings: PlannerSettings | None = None,
) -> list[np.ndarray]:
    """A collision-free joint path from ``start`` to ``goal`` (both included), sampled in the
    box ``[lower, upper]``; the direct edge is tried first.

    Raises:
        PlanningError: the start or goal is in collision, or no path within the iteration budget.
    """
    s = settings or PlannerSettings()
    a, b = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    if not is_free(a):
        raise PlanningError("the start configuration is in collision")
    if not is_free(b):
        raise PlanningError("the goal configuration is in collision")
    if edge_is_free(a, b, is_free, s.resolution):
        return [a, b]
    rng = np.random.default_rng(s.seed)
    trees = (_Tree(a), _Tree(b))
    for it in range(s.max_iterations):
        grow, other = (trees[0], trees[1]) if it % 2 == 0 else (trees[1], trees[0])
        q = rng.uniform(lo, hi)
        status, j = _extend(grow, q, is_free, s)
        if status == "trapped":
            continue
        status2, k = _connect(other, grow.nodes[j], is_free, s)
        if status2 == "reached":
            first, second = (grow.path_to_root(j), other.path_to_root(k)) if grow is trees[0] else (other.path_to_root(k), grow.path_to_root(j))
            path = first[::-1] + second[1:]
            return shortcut(path, is_free, s, rng)
    raise PlanningError(f"no path found in {s.max_iterations} iterations")


def densify(path: Sequence[np.ndarray], resolution: float) -> list[np.ndarray]:
    """Waypoints of ``path`` at most ``resolution`` apart (max norm), for position control."""
    out = [np.asarray(path[0], dtype=np.float64)]
    for a, b in zip(path[:-1], path[1:]):
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        n = max(1, int(np.ceil(np.abs(b - a).max() / resolution)))
        out += [a + (b - a) * (i / n) for i in range(1, n + 1)]
    return out


__all__ = ["PlannerSettings", "PlanningError", "densify", "edge_is_free", "rrt_connect", "shortcut"]
