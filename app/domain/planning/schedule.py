"""The departure scheduler (paper section VI-C): the earliest feasible departure in 30-s steps.

The single entry for planning a flight: ``schedule(planner, ...)`` drives :meth:`Planner.plan` and
:meth:`Planner.check_endpoints`; the planner knows nothing of it.

Times are POSIX seconds. Each try is one time-aware A* at departure ``earliest + k * step_s``.

1. A first pass tries the slots in order with cheap searches: the tight detour limit
   ``quick_detour_ratio``, at most ``quick_expansions`` expansions and the coarser node merging
   ``quick_merge_radius_m``, weighted by ``quick_weight`` when there is traffic to check (bounded
   suboptimal: at most that factor longer than the slot's shortest). A 30-s delay costs less flight time
   than a long detour, and a slot that needs a long search is usually one to skip.
2. A second pass tries the slots the first left open (not those whose origin was occupied) with
   ``max_detour_ratio``, the planner's merge radius and its time budget per try, weighted by
   ``full_weight`` when there is traffic to check (1: exact).

The first route found wins. An optional ``gate`` (e.g. :class:`app.domain.pads.PadGate`) is asked
per slot before its search (``gate(departure, None, ends)``) and on the found route's ETA band at the
destination (``gate(departure, (early, late), ends)``); a reason from it closes the slot for both
passes. An optional ``endpoints`` (e.g. :class:`app.domain.pads.PadChooser`) gives each slot's end
points ``ends`` (the pads' places when a vertiport's pads are spread), or the reason it is closed.
A statically impossible request (endpoint in an NFZ, destination walled in)
fails at once, since no shift can help. The whole call is bounded by ``budget_s`` seconds of CPU time of
the planning thread (default three planner time budgets): on a shared machine a wall-time budget ends
searches that were never given the CPU, and rejects "for a spent budget" while a slot was free. As a
backstop for an overloaded machine (the caller may hold the airspace lock), the call also stops between
tries once ``WALL_CAP`` times that budget of wall time has passed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

from app.domain.layers import FlightBands
from app.domain.occupancy import OccupancyIndex
from app.domain.planning.planner import Planner
from app.domain.planning.route import NoRoute, Route

WALL_CAP = 5.0  # the call also ends after this many times its CPU budget of wall time (between tries)
Point = tuple[float, float]
#: (departure, ETA band at the destination or None, (origin, destination)) -> reason the slot is closed
SlotGate = Callable[[float, tuple[float, float] | None, tuple[Point, Point]], str | None]
#: departure -> the slot's (origin, destination) in local metres, or the reason the slot is closed
SlotEndpoints = Callable[[float], tuple[Point, Point] | str]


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
    gate: SlotGate | None = None,
    layers: FlightBands | None = None,
    endpoints: SlotEndpoints | None = None,
) -> Route:
    """The route at the earliest feasible slot; NoRoute with the reason when no slot works. ``layers``:
    the flight's altitude layers (:meth:`Planner.plan`)."""
    t0 = time.perf_counter()
    slots = departure_slots(float(earliest), float(latest), float(step_s))
    params = planner.params
    total = 3.0 * params.time_budget_s if budget_s is None else float(budget_s)
    end = time.thread_time() + total
    wall_end = t0 + WALL_CAP * total  # an overloaded machine still ends the call (it may hold a lock)
    default_ends = (float(origin_xy[0]), float(origin_xy[1])), (float(dest_xy[0]), float(dest_xy[1]))
    planner.check_endpoints(*default_ends)  # static impossibility: no shift helps
    quick = (params.quick_detour_ratio, params.quick_expansions, params.quick_merge_radius_m)
    passes: list[tuple[float, int | None, float, float]] = [
        (*quick, params.quick_weight),
        (params.max_detour_ratio, None, params.merge_radius_m, params.full_weight),
    ]
    open_slots = list(slots)
    last_reason = ""
    tried = 0
    for ratio, expansions, merge, weight in passes:
        still_open = []
        for dep in open_slots:
            now = time.thread_time()
            if now >= end or time.perf_counter() >= wall_end:
                what = f"{total:g} s (CPU)" if now >= end else f"{WALL_CAP * total:g} s of wall time"
                raise NoRoute(
                    f"scheduler budget of {what} used up after {tried} tries of {len(slots)} "
                    f"departure slots (last: {last_reason})",
                    seconds=time.perf_counter() - t0,
                )
            ends = endpoints(dep) if endpoints is not None else default_ends
            if isinstance(ends, str):
                tried, last_reason = tried + 1, ends
                continue
            closed = gate(dep, None, ends) if gate is not None else None
            if closed is not None:
                tried, last_reason = tried + 1, closed
                continue
            try:
                route = planner.plan(
                    ends[0],
                    ends[1],
                    dep,
                    cruise_speed_mps,
                    occupancy,
                    altitude_band,
                    deadline=min(end, now + params.time_budget_s),
                    max_detour_ratio=ratio,
                    max_expansions=expansions,
                    merge_radius_m=merge,
                    weight=weight,
                    layers=layers,
                )
            except NoRoute as exc:
                tried += 1
                last_reason = exc.reason
                if not exc.departure_blocked:
                    still_open.append(dep)
                continue
            band = (float(route.eta_early[-1]), float(route.eta_late[-1]))
            closed = gate(dep, band, ends) if gate is not None else None
            if closed is None:
                return route
            tried, last_reason = tried + 1, closed
        open_slots = still_open
    raise NoRoute(
        f"no feasible departure in the window ({len(slots)} slots every {step_s:g} s); last: {last_reason}",
        seconds=time.perf_counter() - t0,
    )
