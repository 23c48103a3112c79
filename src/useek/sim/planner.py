"""Joint-space motion planning with OMPL (the Open Motion Planning Library's official Python
bindings): RRT-Connect under a time limit, then OMPL's path simplification.

The simulator enters only through the ``is_free(q) -> bool`` callable (PyBullet collision
checks), so the planner is tested on toy problems. OMPL checks edges at ``resolution`` radians
(Euclidean, in joint space). Planning is deterministic for a seed: OMPL's random number
generators are re-seeded before every query, and every planner object is built afresh.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from useek.checks import check_fields

StateCheck = Callable[[np.ndarray], bool]


class PlanningError(RuntimeError):
    """No collision-free path was found (or the start or goal is in collision)."""


@dataclass(frozen=True)
class PlannerSettings:
    """Motion-planning parameters.

    Attributes:
        time_limit: seconds RRT-Connect may search before the query fails.
        simplify_time: seconds of OMPL path simplification (shortcuts, smoothing) after a solve.
        resolution: joint-space spacing (radians, Euclidean) of the collision checks along an edge.
        step: RRT-Connect's range, the longest tree extension (radians, Euclidean); OMPL's
            default (a fifth of the joint box's diagonal, about 2.5 rad for the Panda) makes
            long edges that are checked at ``resolution`` and mostly fail.
        seed: OMPL's random seed for the query (positive).
    """

    time_limit: float = 2.0
    simplify_time: float = 0.05
    resolution: float = 0.02
    step: float = 0.3
    seed: int = 1

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("time_limit", "resolution", "step"):
            if not getattr(self, name) > 0:
                raise ValueError(f"planner {name} must be positive, got {getattr(self, name)}")
        if self.simplify_time < 0:
            raise ValueError(f"planner simplify_time must be >= 0, got {self.simplify_time}")
        if self.seed < 1:
            raise ValueError(f"planner seed must be a positive integer (OMPL reserves 0), got {self.seed}")


@dataclass(frozen=True)
class PlanResult:
    """A planned path and what it cost: ``seconds`` of planning (solve and simplification)."""

    path: list[np.ndarray]
    seconds: float


def edge_is_free(a: np.ndarray, b: np.ndarray, is_free: StateCheck, resolution: float) -> bool:
    """Every configuration on the straight segment a -> b, at ``resolution`` (Euclidean), is free."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    n = max(1, int(np.ceil(np.linalg.norm(b - a) / resolution)))
    return all(is_free(a + (b - a) * (i / n)) for i in range(1, n + 1))


def _quiet_ompl():
    from ompl import base, geometric, util

    util.setLogLevel(util.LogLevel.LOG_NONE)
    return base, geometric, util


def plan_path(
    start: Sequence[float],
    goal: Sequence[float],
    is_free: StateCheck,
    lower: Sequence[float],
    upper: Sequence[float],
    settings: PlannerSettings | None = None,
) -> PlanResult:
    """A collision-free joint path from ``start`` to ``goal`` (both included) inside the box
    ``[lower, upper]``: the straight edge when it is free, else OMPL's RRT-Connect, simplified.

    Raises:
        PlanningError: the start or goal is in collision or outside the bounds, or no path was
            found within ``settings.time_limit``.
    """
    s = settings or PlannerSettings()
    a, b = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    if not (a.shape == b.shape == lo.shape == hi.shape and a.ndim == 1):
        raise ValueError(f"start {a.shape}, goal {b.shape} and bounds {lo.shape}/{hi.shape} must be vectors of one length")
    began = time.perf_counter()
    if not is_free(a):
        raise PlanningError("the start configuration is in collision")
    if not is_free(b):
        raise PlanningError("the goal configuration is in collision")
    if edge_is_free(a, b, is_free, s.resolution):
        return PlanResult([a, b], time.perf_counter() - began)
    path = _ompl_rrt_connect(a, b, is_free, lo, hi, s)
    return PlanResult(path, time.perf_counter() - began)


def _ompl_rrt_connect(a: np.ndarray, b: np.ndarray, is_free: StateCheck, lo: np.ndarray, hi: np.ndarray, s: PlannerSettings) -> list[np.ndarray]:
    base, geometric, util = _quiet_ompl()
    dim = a.shape[0]
    util.RNG.setSeed(int(s.seed))  # before any sampler of this query is made: deterministic
    space = base.RealVectorStateSpace(dim)
    bounds = base.RealVectorBounds(dim)
    for i in range(dim):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    setup = geometric.SimpleSetup(space)
    setup.setStateValidityChecker(lambda state: bool(is_free(np.array([state[i] for i in range(dim)]))))
    info = setup.getSpaceInformation()
    info.setStateValidityCheckingResolution(s.resolution / space.getMaximumExtent())
    start, goal = space.allocState(), space.allocState()
    for i in range(dim):
        start[i], goal[i] = float(a[i]), float(b[i])
    setup.setStartAndGoalStates(start, goal)
    planner = geometric.RRTConnect(info)
    planner.setRange(float(s.step))
    setup.setPlanner(planner)
    solved = setup.solve(float(s.time_limit))
    if not (solved and setup.haveExactSolutionPath()):
        raise PlanningError(f"no path found within {s.time_limit:g} s")
    if s.simplify_time > 0:
        setup.simplifySolution(float(s.simplify_time))
    found = setup.getSolutionPath()
    path = [np.array([found.getState(k)[i] for i in range(dim)]) for k in range(found.getStateCount())]
    path[0], path[-1] = a.copy(), b.copy()
    return path


def densify(path: Sequence[np.ndarray], resolution: float) -> list[np.ndarray]:
    """Waypoints of ``path`` at most ``resolution`` apart (max norm), for position control."""
    out = [np.asarray(path[0], dtype=np.float64)]
    for a, b in zip(path[:-1], path[1:]):
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        n = max(1, int(np.ceil(np.abs(b - a).max() / resolution)))
        out += [a + (b - a) * (i / n) for i in range(1, n + 1)]
    return out


__all__ = ["PlanResult", "PlannerSettings", "PlanningError", "densify", "edge_is_free", "plan_path"]
