"""Planning one flight at several departure slots in one search (see :mod:`~app.domain.planning.astar_slots`).

Frames and units: local metres, POSIX seconds, m/s. :func:`plan_slots` tests each slot's endpoints in
time (origin free at departure, destination free at some feasible arrival), runs one
:class:`~app.domain.planning.astar_slots.SlotSearch` over the open slots, and turns each goal it finds
into a route at the earliest of the goal's slots that passes: the rope pull and the final check of
:meth:`Planner.plan` at that slot's own timing, then the caller's ``accept``. A slot that fails them is
closed and the search goes on.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from app.domain.occupancy import OccupancyIndex
from app.domain.planning.astar import check_endpoints_in_time
from app.domain.planning.astar_slots import MAX_SLOTS, SlotSearch, slots_of
from app.domain.planning.heuristics import VisibilityHeuristic
from app.domain.planning.planner import Planner
from app.domain.planning.postprocess import rope_pull
from app.domain.planning.route import NoRoute, Route

Accept = Callable[[Route], str | None]  # a route -> None (taken) or the reason it is refused


def slot_search_applies(planner: Planner) -> bool:
    """Whether :func:`plan_slots` applies to the planner's params (the improved A* with the exact,
    consistent visibility heuristic; the paper's variant and the extreme-vertex heuristic search
    slot by slot)."""
    p = planner.params
    return p.variant == "improved" and p.heuristic == "visibility"


def plan_slots(
    planner: Planner,
    origin: tuple[float, float],
    dest: tuple[float, float],
    departures: Sequence[float],
    cruise_speed_mps: float,
    occupancy: OccupancyIndex | None,
    altitude_band: tuple[float, float] | None,
    deadline: float,
    accept: Accept | None = None,
) -> Route:
    """The route of earliest arrival over ``departures`` (POSIX s, ascending, at most
    :data:`~app.domain.planning.astar_slots.MAX_SLOTS`) that ``accept`` takes; NoRoute with the
    reason (``departure_blocked`` when the origin is held at every slot). ``deadline``: a
    ``time.thread_time()`` value (CPU seconds of the planning thread)."""
    t_start = time.perf_counter()
    p = planner.params
    deps = [float(d) for d in departures]
    if not 0 < len(deps) <= MAX_SLOTS:
        raise ValueError(f"between 1 and {MAX_SLOTS} departures per slot search")
    v = float(cruise_speed_mps)
    if not (math.isfinite(v) and v > p.speed_uncertainty_mps):
        raise ValueError(f"cruise speed must exceed the speed uncertainty ({p.speed_uncertainty_mps:g} m/s)")
    planner.check_endpoints(origin, dest)
    shifts = planner.shifts(deps, dest, v, occupancy, altitude_band)
    if shifts is None:
        raise ValueError("plan_slots needs something to check in time (occupancy or time-windowed NFZs)")
    h_memo, succ_memo = planner.memo_of(dest)
    heur = VisibilityHeuristic(planner.geom, planner.goal_table(dest), memo=h_memo)
    shortest = float(heur.evaluate(np.array([origin]))[0][0])
    if not math.isfinite(shortest):
        raise NoRoute("the destination is unreachable from the origin")
    open_mask, l_arr, reasons, blocked = 0, [math.inf] * len(deps), [], 0
    for k, dep in enumerate(deps):
        try:
            l_arr[k] = check_endpoints_in_time(origin, dest, shortest, p.max_detour_ratio, shifts.at(dep))
        except NoRoute as exc:
            reasons.append(exc.reason)
            blocked += exc.departure_blocked
            continue
        open_mask |= 1 << k
    if not open_mask:
        raise NoRoute(
            reasons[-1], departure_blocked=blocked == len(deps), seconds=time.perf_counter() - t_start
        )
    passes = [
        (
            replace(p, max_detour_ratio=p.quick_detour_ratio, merge_radius_m=p.quick_merge_radius_m),
            p.quick_expansions,
        ),
        (p, None),
    ]
    expanded = 0
    for params, cap in passes:
        search = SlotSearch(
            planner.geom,
            heur.evaluate,
            origin,
            dest,
            params,
            shifts,
            open_mask,
            l_arr,
            shortest,
            deadline,
            cap,
            succ_memo,
        )
        try:
            for path, mask in search.goals():
                for k in slots_of(mask & search.open_mask):
                    timing = shifts.at(deps[k])
                    final = rope_pull(path, planner.geom, p.max_turn_rad, timing, beta=p.beta)
                    if not planner.valid(final, timing):  # never return an unchecked shortcut
                        final = path
                        if not planner.valid(final, timing):
                            reason = "internal check failed: the search produced an invalid route"
                            reasons.append(reason)
                            search.open_mask &= ~(1 << k)
                            open_mask &= ~(1 << k)
                            continue
                    seconds = time.perf_counter() - t_start
                    route = planner.route(
                        final, deps[k], shifts.base.band, expanded + search.expanded, seconds
                    )
                    refused = accept(route) if accept is not None else None
                    if refused is None:
                        return route
                    reasons.append(refused)
                    search.open_mask &= ~(1 << k)
                    open_mask &= ~(1 << k)  # refused slots stay closed in the next pass
        except NoRoute as exc:
            expanded += search.expanded
            exc.expanded = expanded
            exc.seconds = time.perf_counter() - t_start
            if "time budget" in exc.reason or params is p or not open_mask:
                if reasons and not open_mask:
                    exc.reason = f"{exc.reason}; last slot refused: {reasons[-1]}"
                raise
    raise NoRoute("no open departure slot left", expanded=expanded)
