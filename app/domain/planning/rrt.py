"""RRT baselines from OMPL (optional extra ``rrt``: ``pip install .[rrt]``), for the paper's Table I.

Plans in the same free space as the A* (buffered static NFZs, shrunk bounds; local metres): a state is
valid when it lies in free space, a motion when its segment crosses no free-space edge (exact, via
:meth:`StaticGeometry.segments_clear`, not sampled). ``rrtconnect`` returns the first path found (what
the paper's previous work used); ``rrtstar`` keeps improving the path length until the time limit.
No path simplification is applied.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from app.domain.planning.visibility import StaticGeometry

PLANNERS = ("rrtconnect", "rrtstar")


@dataclass(frozen=True)
class RrtResult:
    path: np.ndarray  # (n, 2) local metres
    length_m: float
    seconds: float
    exact: bool  # OMPL reached the goal exactly (not just the nearest state)


def _ompl() -> tuple[Any, Any, Any]:
    """OMPL's base, geometric and util modules (an optional extra, untyped)."""
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as exc:  # pragma: no cover - depends on the optional extra
        raise ImportError("the RRT baseline needs OMPL: pip install '.[rrt]'") from exc
    return ob, og, ou


def rrt_plan(
    geom: StaticGeometry,
    origin: tuple[float, float],
    dest: tuple[float, float],
    planner: str = "rrtconnect",
    time_limit_s: float = 2.0,
    range_m: float | None = None,
    seed: int | None = None,
) -> RrtResult | None:
    """One OMPL run; None when no path was found within ``time_limit_s``."""
    if planner not in PLANNERS:
        raise ValueError(f"planner must be one of {PLANNERS}")
    ob, og, ou = _ompl()
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    if seed is not None:
        ou.RNG.setSeed(int(seed))
    minx, miny, maxx, maxy = geom.free.bounds
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, minx)
    bounds.setHigh(0, maxx)
    bounds.setLow(1, miny)
    bounds.setHigh(1, maxy)
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    free = geom.free

    def valid(state: Any) -> bool:  # an OMPL state
        return bool(shapely.contains_xy(free, state[0], state[1]))

    motion_validator: Any = ob.MotionValidator  # OMPL's base class (untyped)

    class SegmentValidator(motion_validator):
        def checkMotion(self, s1: Any, s2: Any, *rest: Any) -> bool:  # noqa: N802 - OMPL's name
            return valid(s2) and geom.segment_clear((s1[0], s1[1]), (s2[0], s2[1]))

    si.setStateValidityChecker(valid)
    validator = SegmentValidator(si)
    si.setMotionValidator(validator)
    si.setup()
    setup = og.SimpleSetup(si)
    start = space.allocState()
    goal = space.allocState()
    start[0], start[1] = float(origin[0]), float(origin[1])
    goal[0], goal[1] = float(dest[0]), float(dest[1])
    setup.setStartAndGoalStates(start, goal)
    algo = og.RRTConnect(si) if planner == "rrtconnect" else og.RRTstar(si)
    if range_m is not None:
        algo.setRange(float(range_m))
    setup.setPlanner(algo)
    t0 = time.perf_counter()
    status = setup.solve(float(time_limit_s))
    seconds = time.perf_counter() - t0
    result = None
    if setup.haveSolutionPath():
        path = setup.getSolutionPath()
        pts = np.array([(s[0], s[1]) for s in path.getStates()], dtype=float)
        exact = "Exact" in str(status)
        if exact:
            result = RrtResult(pts, float(np.sum(np.hypot(*np.diff(pts, axis=0).T))), seconds, exact)
    setup.clear()
    del setup, algo, validator, si, space
    return result
