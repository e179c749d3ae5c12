"""Compile (or load from numba's cache) the planner's kernels before the first request needs them.

The first call of a compiled kernel compiles it, or loads it from ``__pycache__`` (about 0.5 s a
process once cached, a few seconds the first time on a machine). :func:`warm_kernels` runs one tiny
windowed check that reaches every kernel (pieces, pair screen, de-duplication), so a service process
pays that at start-up rather than in its first plan.
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import Point

from app.domain.occupancy import Obstacle4D, OccupancyIndex
from app.domain.planning.deconflict import TimeChecker
from app.domain.planning.route import EtaBand
from app.domain.planning.timing import FlightTiming


def warm_kernels() -> bool:
    """Run one small check through every kernel; True when it saw the obstacle it should (a sanity
    check of the compiled code, local metres and POSIX s)."""
    index = OccupancyIndex(bin_s=60.0)
    index.add(
        "a",
        [
            Obstacle4D(
                "a",
                Point(0.0, 0.0).buffer(30.0),
                0.0,
                100.0,
                0.0,
                100.0,
                (0.0, 0.0),
                ((100.0, 0.0), (0.0, 100.0)),
            )
        ],
    )
    index.add("b", [Obstacle4D("b", Point(5000.0, 0.0).buffer(30.0), 0.0, 100.0)])
    timing = FlightTiming(
        TimeChecker(index, [], 50.0, 50.0, (0.0, 100.0), with_delta=True),
        0.0,
        EtaBand(20.0, 1.0, 30.0),
        10.0,
        2.0,
    )
    p = np.array([[-400.0, 0.0], [-400.0, 0.0]])
    q = np.array([[400.0, 0.0], [-400.0, 3000.0]])
    ok, _ = timing.check_legs(p, q, 0.0, np.array([800.0, 3000.0]))  # union path and general path
    return (not bool(ok[0])) and bool(ok[1])
