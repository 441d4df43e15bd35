"""Joint-space path planning with OMPL (RRT-Connect by default) and the cell's collision checker.

The checker is OMPL's state validity checker (one configuration) and motion validator (an
edge, stepped by :class:`~tamp.motion.collision.CellCollisionChecker`'s edge step). A
direct edge is tried first; the sampling box is the joint limits clipped to the start-goal
bounding box grown by ``margin_rad`` (a second try uses the full limits).

With a ``LevelSubspace`` (a carry) OMPL samples its 4 coordinates (q1, q2, q3, q6) and
every state and edge is mapped to the full configuration, so the tool stays pointing down
on every waypoint and every straight edge between them.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from .collision import CellCollisionChecker
from .kinematics import LEVEL_FREE_JOINTS, LevelSubspace

ou.setLogLevel(ou.LOG_WARN)
PLANNERS = {"rrtconnect": og.RRTConnect, "rrt": og.RRT, "rrtstar": og.RRTstar}


@dataclass
class PathResult:
    """``path`` (n, 6) waypoints from start to goal (None on failure), ``status`` text, seconds spent."""

    path: np.ndarray | None
    status: str
    seconds: float


class _DrakeMotionValidator(ob.MotionValidator):
    def __init__(self, si, collision: CellCollisionChecker, to_q):
        super().__init__(si)
        self._collision, self._to_q = collision, to_q

    def checkMotion(self, s1, s2, *last_valid):
        return self._collision.edge_free(self._to_q(s1), self._to_q(s2))


def _set_seed(seed: int) -> None:
    # OMPL allows one global seed per process, before its first random number
    if not getattr(_set_seed, "done", False):
        ou.RNG.setSeed(int(seed) + 1)
        _set_seed.done = True


def plan_path(collision: CellCollisionChecker, q_start, q_goal, lower, upper, *, time_limit_s: float = 1.0,
              planner: str = "rrtconnect", margin_rad: float = 1.2, simplify: bool = True, seed: int = 0,
              subspace: LevelSubspace | None = None) -> PathResult:
    """A collision-free joint path (n, 6) from ``q_start`` to ``q_goal`` (both (6,) rad); with
    ``subspace`` both must lie in it (ValueError otherwise) and so does every waypoint."""
    t0 = time.perf_counter()
    q_start, q_goal = np.asarray(q_start, float), np.asarray(q_goal, float)
    if subspace is not None and subspace.offset(np.stack([q_start, q_goal])) > 1e-6:
        raise ValueError(f"start and goal are not both in {subspace} (offset {subspace.offset(np.stack([q_start, q_goal])):.3g} rad)")
    if not collision.config_free(q_start):
        return PathResult(None, "start in collision", time.perf_counter() - t0)
    if not collision.config_free(q_goal):
        return PathResult(None, "goal in collision", time.perf_counter() - t0)
    if collision.edge_free(q_start, q_goal):
        return PathResult(np.stack([q_start, q_goal]), "direct", time.perf_counter() - t0)
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}; known: {', '.join(PLANNERS)}")
    _set_seed(seed)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    boxes = [(np.maximum(lower, np.minimum(q_start, q_goal) - margin_rad),
              np.minimum(upper, np.maximum(q_start, q_goal) + margin_rad)), (lower, upper)]
    for k, (lo, hi) in enumerate(boxes):
        remaining = time_limit_s - (time.perf_counter() - t0)
        if remaining <= 0.0:
            break
        path = _solve(collision, q_start, q_goal, lo, hi, remaining if k else 0.6 * remaining, planner, simplify,
                      subspace, (lower, upper))
        if path is not None:
            return PathResult(path, "planned", time.perf_counter() - t0)
    return PathResult(None, "no path within the time limit", time.perf_counter() - t0)


def _solve(collision, q_start, q_goal, lo, hi, time_limit_s, planner, simplify, subspace, limits) -> np.ndarray | None:
    dim = 6 if subspace is None else len(LEVEL_FREE_JOINTS)
    x_start, x_goal = (q_start, q_goal) if subspace is None else (subspace.reduce(q_start)[0], subspace.reduce(q_goal)[0])
    if subspace is not None:
        lo, hi = lo[list(LEVEL_FREE_JOINTS)], hi[list(LEVEL_FREE_JOINTS)]
    lower, upper = limits

    def to_q(s) -> np.ndarray:
        x = np.array([s[i] for i in range(dim)])
        return x if subspace is None else subspace.full(x)[0]

    def valid(s):
        q = np.asarray(to_q(s))
        # the implied q4 of a subspace state may leave its limits
        return bool(np.all(q >= lower) and np.all(q <= upper)) and collision.config_free(q)

    space = ob.RealVectorStateSpace(dim)
    bounds = ob.RealVectorBounds(dim)
    for i in range(dim):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(valid)
    si = setup.getSpaceInformation()
    validator = _DrakeMotionValidator(si, collision, to_q)
    si.setMotionValidator(validator)
    start, goal = space.allocState(), space.allocState()
    for i in range(dim):
        start[i], goal[i] = float(x_start[i]), float(x_goal[i])
    setup.setStartAndGoalStates(start, goal)
    algo = PLANNERS[planner](si)
    if hasattr(algo, "setRange"):
        algo.setRange(1.0)
    setup.setPlanner(algo)
    solved = setup.solve(float(time_limit_s))
    if not solved or not setup.haveExactSolutionPath():
        return None
    if simplify:
        setup.simplifySolution(min(0.05, float(time_limit_s)))
    p = setup.getSolutionPath()
    return np.array([to_q(p.getState(k)) for k in range(p.getStateCount())])
