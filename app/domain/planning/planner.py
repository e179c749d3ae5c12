"""The route planner: static geometry built once per airspace, one-shot time-aware A* per request.

Frames and units: positions in the airspace's local frame (metres), times POSIX seconds, speeds m/s,
altitudes metres.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from app.domain.airspace import Airspace
from app.domain.layers import FlightBands
from app.domain.occupancy import Obstacle4D, OccupancyIndex, reservation_obstacles
from app.domain.planning.astar import SearchProblem, search
from app.domain.planning.deconflict import TimeChecker, is_full_static, nfz_obstacles
from app.domain.planning.heuristics import ExtremeVertexHeuristic, VisibilityHeuristic
from app.domain.planning.params import PlannerParams
from app.domain.planning.postprocess import legs_ok, rope_pull, turn_angles
from app.domain.planning.route import EtaBand, NoRoute, Route, eta_profile
from app.domain.planning.timing import FlightTiming
from app.domain.planning.visibility import GoalTable, StaticGeometry

_TABLE_CACHE = 64
_MEMO_GOALS = 8  # goals whose search memos are kept


def _xy(value: Sequence[float], what: str) -> tuple[float, float]:
    try:
        x, y = float(value[0]), float(value[1])
    except (TypeError, ValueError, IndexError) as exc:
        raise ValueError(f"{what} must be an (x, y) pair of metres") from exc
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"{what} must be finite")
    return x, y


class Planner:
    """Plans routes in one airspace. Builds and caches the buffered obstacles and the visibility graph at
    construction, and the per-goal distance tables on first use. Not thread-safe.

    Static NFZs without altitude band form the static geometry (and the exact heuristic). NFZs with a
    time window or an altitude band are checked as 4D obstacles against each connection's ETA window
    and the flight's altitude band (all altitudes when it is None), keeping the clearance."""

    def __init__(self, airspace: Airspace, params: PlannerParams = PlannerParams()) -> None:
        self.airspace = airspace
        self.params = params
        self.geom = StaticGeometry(
            airspace.bounds,
            [z.polygon for z in airspace.nfzs if is_full_static(z)],
            params.clearance_m,
            params.quad_segs,
        )
        self._nfz_obstacles = nfz_obstacles(airspace.nfzs)
        self._tables: OrderedDict[tuple[float, float], GoalTable] = OrderedDict()
        # per goal: memoised heuristic values and static successor checks, shared by its searches
        self._memos: dict[tuple[float, float], tuple[dict, dict]] = {}

    # ------------------------------------------------------------------ static reference
    def goal_table(self, dest_xy: Sequence[float]) -> GoalTable:
        key = _xy(dest_xy, "destination")
        table = self._tables.get(key)
        if table is None:
            table = self.geom.goal_table(key)
            self._tables[key] = table
            if len(self._tables) > _TABLE_CACHE:
                old, _ = self._tables.popitem(last=False)
                self._memos.pop(old, None)
        else:
            self._tables.move_to_end(key)
        return table

    def clear_goal_cache(self) -> None:
        """Forget the per-goal distance tables and memos (the next plan to each goal is cold again)."""
        self._tables.clear()
        self._memos.clear()

    def _memo(self, dest: tuple[float, float]) -> tuple[dict, dict]:
        memo = self._memos.pop(dest, None)
        if memo is None:
            memo = ({}, {})
        self._memos[dest] = memo  # most recent last
        while len(self._memos) > _MEMO_GOALS:
            self._memos.pop(next(iter(self._memos)))
        return memo

    def check_endpoints(self, o: tuple[float, float], d: tuple[float, float]) -> None:
        """NoRoute when no departure time can help: an endpoint outside the free airspace, or the two in
        different free-space components (local metres)."""
        c = self.params.clearance_m
        for name, p in (("origin", o), ("destination", d)):
            if not self.geom.contains(p):
                raise NoRoute(
                    f"the {name} ({p[0]:.0f}, {p[1]:.0f}) m is outside the free airspace: inside an NFZ, "
                    f"outside the bounds, or within the clearance ({c:g} m, buffered to "
                    f"{self.geom.buffer_m:.2f} m) of one"
                )
        co, cd = self.geom.component_of(o), self.geom.component_of(d)
        if co != cd:
            raise NoRoute(
                "the destination is unreachable: no-fly zones (with the clearance of "
                f"{c:g} m) separate it from the origin"
            )

    def shortest_length(self, origin_xy: Sequence[float], dest_xy: Sequence[float]) -> float:
        """Exact visibility-graph shortest length (metres) with the same clearance; raises NoRoute."""
        o, d = _xy(origin_xy, "origin"), _xy(dest_xy, "destination")
        self.check_endpoints(o, d)
        hv, _ = VisibilityHeuristic(self.geom, self.goal_table(d)).evaluate(np.array([o]))
        if not math.isfinite(hv[0]):
            raise NoRoute("the destination is unreachable from the origin")
        return float(hv[0])

    def place_test(
        self,
        occupancy: OccupancyIndex | None,
        altitude_band: tuple[float, float] | None,
        layers: FlightBands | None = None,
    ) -> Callable[[tuple[float, float], float, float], bool]:
        """``free(place, t0, t1)``: whether a flight may stand at ``place`` (local metres) over [t0, t1]
        (POSIX s), by the planner's own test of a zero-length leg there against ``occupancy`` and the
        time-windowed NFZs (in the band of ``layers`` near its endpoints, else ``altitude_band``)."""
        checker = self._checker(occupancy, altitude_band, layers)

        def free(place: tuple[float, float], t0: float, t1: float) -> bool:
            if checker is None:
                return True
            here = np.array([place], dtype=float)
            ok, _ = checker.check(here, here, np.array([t0]), np.array([t1]))
            return bool(ok[0])

        return free

    # ------------------------------------------------------------------ planning
    def _checker(
        self,
        occupancy: OccupancyIndex | None,
        altitude_band: tuple[float, float] | None,
        layers: FlightBands | None = None,
    ) -> TimeChecker | None:
        checker = TimeChecker(
            occupancy,
            self._nfz_obstacles,
            self.params.separation_m,
            self.params.clearance_m,
            altitude_band,
            with_delta=self.params.beta > 0,
            layers=layers,
        )
        return None if checker.empty else checker

    def plan(
        self,
        origin_xy: Sequence[float],
        dest_xy: Sequence[float],
        departure: float,
        cruise_speed_mps: float,
        occupancy: OccupancyIndex | None = None,
        altitude_band: tuple[float, float] | None = None,
        deadline: float | None = None,
        max_detour_ratio: float | None = None,
        max_expansions: int | None = None,
        merge_radius_m: float | None = None,
        weight: float | None = None,
        layers: FlightBands | None = None,
    ) -> Route:
        """A conflict-free route departing at ``departure`` (POSIX s); raises NoRoute with the reason.

        ``deadline`` (a time.thread_time() value: CPU seconds of the planning thread) overrides the
        params' time budget, ``max_detour_ratio``
        the params' detour limit, ``merge_radius_m`` their node merging and ``weight`` their weighted-A*
        factor when there is something to check in time (occupancy or time-windowed NFZs; a static
        search keeps the params' weight); ``max_expansions`` caps the A* expansions (NoRoute beyond).
        ``layers`` (altitude layers, :mod:`app.domain.layers`): each leg is checked in its own band
        (the vicinity band near the endpoints, the cruise layer elsewhere) instead of ``altitude_band``.
        """
        t_start = time.perf_counter()
        p = self.params
        if max_detour_ratio is not None and max_detour_ratio != p.max_detour_ratio:
            r = float(max_detour_ratio)
            p = replace(p, max_detour_ratio=r, quick_detour_ratio=min(p.quick_detour_ratio, r))
        if merge_radius_m is not None and merge_radius_m != p.merge_radius_m:
            p = replace(p, merge_radius_m=float(merge_radius_m))
        o, d = _xy(origin_xy, "origin"), _xy(dest_xy, "destination")
        if not math.isfinite(float(departure)):
            raise ValueError("departure must be a finite POSIX time")
        v = float(cruise_speed_mps)
        if not (math.isfinite(v) and v > p.speed_uncertainty_mps and v > 0):
            raise ValueError(
                f"cruise speed must exceed the speed uncertainty ({p.speed_uncertainty_mps:g} m/s), got {v:g}"
            )
        if altitude_band is not None and not altitude_band[0] <= altitude_band[1]:
            raise ValueError("altitude_band must be (lower, upper) with lower <= upper")
        self.check_endpoints(o, d)
        if deadline is None:
            deadline = time.thread_time() + p.time_budget_s
        checker = self._checker(occupancy, altitude_band, layers)
        band = EtaBand(v, p.speed_uncertainty_mps, p.along_track_tolerance_m)
        timing = (
            FlightTiming(
                checker,
                float(departure),
                band,
                p.window_s,
                p.window_margin_s,
                d,
                p.arrival_tail_s,
            )
            if checker is not None
            else None
        )
        if weight is not None and weight != p.weight and timing is not None:  # static searches stay exact
            p = replace(p, weight=float(weight))
        if o == d:
            path = np.array([o, d])
            expanded = 0
        else:
            table = self.goal_table(d)
            h_memo, succ_memo = self._memo(d)
            exact_heur = VisibilityHeuristic(self.geom, table, memo=h_memo)
            shortest = float(exact_heur.evaluate(np.array([o]))[0][0])
            if not math.isfinite(shortest):
                raise NoRoute("the destination is unreachable from the origin")
            heur: VisibilityHeuristic | ExtremeVertexHeuristic
            if p.heuristic == "visibility":
                heur = exact_heur
                consistent = True
            else:
                heur = ExtremeVertexHeuristic(self.geom, d, p.omega)
                consistent = False
            try:
                res = search(
                    SearchProblem(
                        self.geom,
                        heur.evaluate,
                        o,
                        d,
                        p,
                        deadline,
                        consistent=consistent,
                        timing=timing,
                        shortest_m=shortest,
                        max_expansions=max_expansions,
                        succ_memo=succ_memo if consistent else None,
                    )
                )
            except NoRoute as exc:
                exc.seconds = time.perf_counter() - t_start
                raise
            expanded = res.expanded
            path = res.path
            if p.variant != "paper":  # the paper has no rope pull
                path = rope_pull(res.path, self.geom, p.max_turn_rad, timing, beta=p.beta)
            if not self._valid(path, timing):  # never return an unchecked shortcut
                path = res.path
                if not self._valid(path, timing):
                    raise NoRoute("internal check failed: the search produced an invalid route", expanded)
        _, eta, early, late = eta_profile(
            path, float(departure), v, p.speed_uncertainty_mps, p.along_track_tolerance_m
        )
        length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
        return Route(
            waypoints=path,
            eta=eta,
            eta_early=early,
            eta_late=late,
            departure=float(departure),
            cruise_speed_mps=v,
            length_m=length,
            expanded=expanded,
            seconds=time.perf_counter() - t_start,
            band=band,
        )

    def corridor(
        self,
        owner: str,
        route: Route,
        altitude_band: tuple[float, float] | None,
        layers: FlightBands | None = None,
    ) -> list[Obstacle4D]:
        """The provisional corridor ``route`` holds: the pieces the windowed check kept clear, buffered by
        the separation (local metres, POSIX seconds), each in the band its legs were checked in (with
        ``layers``). Needs windowed params (``window_s`` set)."""
        p = self.params
        if p.window_s is None:
            raise ValueError("a corridor needs windowed planner params (window_s)")
        return reservation_obstacles(
            owner,
            route,
            p.separation_m,
            altitude_band,
            p.window_s,
            p.window_margin_s,
            p.arrival_tail_s,
            layers=layers,
        )

    def still_clear(
        self,
        route: Route,
        occupancy: OccupancyIndex | None,
        altitude_band: tuple[float, float] | None,
        layers: FlightBands | None = None,
    ) -> bool:
        """True when ``route`` (planned by a planner of this airspace, perhaps against an older
        occupancy) passes the check :meth:`plan` ends with against this planner's airspace and
        ``occupancy``: endpoints in free airspace, static geometry, turn limit, and every leg clear in
        its ETA window of the occupancy and the time-windowed NFZs (local metres, POSIX s)."""
        p = self.params
        path = np.asarray(route.waypoints, dtype=float)
        try:
            self.check_endpoints(_xy(path[0], "origin"), _xy(path[-1], "destination"))
        except NoRoute:
            return False
        checker = self._checker(occupancy, altitude_band, layers)
        band = route.band or EtaBand(
            route.cruise_speed_mps, p.speed_uncertainty_mps, p.along_track_tolerance_m
        )
        timing = (
            FlightTiming(
                checker,
                float(route.departure),
                band,
                p.window_s,
                p.window_margin_s,
                _xy(path[-1], "destination"),
                p.arrival_tail_s,
            )
            if checker is not None
            else None
        )
        return self._valid(path, timing)

    def _valid(self, path: np.ndarray, timing: FlightTiming | None) -> bool:
        if len(path) >= 2 and not self.geom.segments_clear(path[:-1], path[1:]).all():
            return False
        if len(turn_angles(path)) and turn_angles(path).max() > self.params.max_turn_rad + 1e-6:
            return False
        if timing is not None and len(path) >= 2:
            return legs_ok(path, 0.0, timing)
        return True
