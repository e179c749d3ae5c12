"""The departure scheduler (paper section VI-C): the earliest feasible departure in 30-s steps.

Times are POSIX seconds. Each try is one time-aware A* at departure ``earliest + k * step_s``; the first
route found wins. A statically impossible request (endpoint in an NFZ, destination walled in) fails at
once, since no shift can help. The whole call is bounded by ``budget_s`` wall seconds (default three
planner time budgets); each try by the planner's own time budget.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from app.domain.occupancy import OccupancyIndex
from app.domain.planning.route import NoRoute, Route

if TYPE_CHECKING:
    from app.domain.planning.planner import Planner


def departure_slots(earliest: float, latest: float, step_s: float) -> list[float]:
    """earliest, earliest + step_s, ... up to and including latest (POSIX s)."""
    if not (math.isfinite(earliest) and math.isfinite(latest)):
        raise ValueError("earliest and latest must be finite POSIX times")
    if latest < earliest:
        raise ValueError("latest departure is before the earliest")
    if not step_s > 0:
        raise ValueError("step_s must be > 0")
    n = int(math.floor((latest - earliest) / step_s + 1e-9))
    return [earliest + k * step_s for k in range(n + 1)]


def schedule(
    planner: Planner,
    origin_xy: Sequence[float],
    dest_xy: Sequence[float],
    earliest: float,
    latest: float,
    cruise_speed_mps: float,
    occupancy: OccupancyIndex | None = None,
    altitude_band: tuple[float, float] | None = None,
    step_s: float = 30.0,
    budget_s: float | None = None,
) -> Route:
    """The route at the earliest feasible slot; NoRoute with the reason when no slot works."""
    t0 = time.perf_counter()
    slots = departure_slots(float(earliest), float(latest), float(step_s))
    total = 3.0 * planner.params.time_budget_s if budget_s is None else float(budget_s)
    end = t0 + total
    planner._check_endpoints(  # static impossibility: no shift helps
        (float(origin_xy[0]), float(origin_xy[1])), (float(dest_xy[0]), float(dest_xy[1]))
    )
    last_reason = ""
    tried = 0
    for dep in slots:
        now = time.perf_counter()
        if now >= end:
            raise NoRoute(
                f"scheduler budget of {total:g} s used up after {tried} of {len(slots)} departure slots "
                f"(last: {last_reason})",
                seconds=now - t0,
            )
        try:
            route = planner.plan(
                origin_xy,
                dest_xy,
                dep,
                cruise_speed_mps,
                occupancy,
                altitude_band,
                deadline=min(end, now + planner.params.time_budget_s),
            )
        except NoRoute as exc:
            tried += 1
            last_reason = exc.reason
            continue
        return route
    raise NoRoute(
        f"no feasible departure in the window ({len(slots)} slots every {step_s:g} s); last: {last_reason}",
        seconds=time.perf_counter() - t0,
    )
