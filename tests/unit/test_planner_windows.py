"""The bounded ETA band, the windowed corridor check, and the two-pass scheduler."""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest
from shapely.geometry import Point, box

from app.domain.occupancy import Obstacle4D, OccupancyIndex, reservation_obstacles
from app.domain.planning import NoRoute, Planner, PlannerParams, schedule
from app.domain.planning.route import EtaBand
from tests.unit.planner_helpers import simple_airspace

SPEED = 15.0
WINDOWED = PlannerParams(
    separation_m=40.0, window_s=10.0, window_margin_s=2.0, arrival_tail_s=10.0, along_track_tolerance_m=40.0
)


def _corridor_conflicts(route, width: float, occ_obstacles, params: PlannerParams) -> list:
    """Pieces of route's own corridor that meet an obstacle in time, altitude and space (shapely only)."""
    mine = reservation_obstacles(
        "me", route, width, None, params.window_s, params.window_margin_s, params.arrival_tail_s
    )
    bad = []
    for a in mine:
        for b in occ_obstacles:
            if (
                a.time_start <= b.time_end
                and b.time_start <= a.time_end
                and a.footprint.intersects(b.footprint)
            ):
                bad.append((a.time_start, b.owner))
    return bad


def test_band_drift_is_bounded_by_the_tolerance_and_inverts_its_times():
    band = EtaBand(15.0, 1.0, 40.0)
    t = np.array([0.0, 10.0, 40.0, 100.0, 1000.0])
    assert np.allclose(band.progress_high(t) - 15.0 * t, [0, 10, 40, 40, 40])
    assert np.allclose(15.0 * t - band.progress_low(t), [0, 10, 40, 40, 40])
    s = np.linspace(0.0, 20_000.0, 101)
    assert np.allclose(band.progress_high(band.earliest(s)), s)
    assert np.allclose(band.progress_low(band.latest(s))[s > 0], s[s > 0])
    plain = EtaBand(15.0, 1.0)  # no schedule keeping: the drift grows with time
    assert plain.progress_high(1000.0) == pytest.approx(16_000.0)
    with pytest.raises(ValueError):
        EtaBand(1.0, 1.0)


def test_windowed_check_covers_the_corridor_window_where_the_plain_check_does_not():
    from app.domain.planning.deconflict import TimeChecker
    from app.domain.planning.timing import FlightTiming

    band = EtaBand(SPEED, 1.0, 40.0)
    # a volume 50 m into the leg [1500, 1800] m from 90 to 96 s: before the leg's earliest time
    # (1460 / 15 = 97.3 s), but inside the corridor of window [88, 102] s (it reaches 15 x 102 + 40 m)
    occ = OccupancyIndex(bin_s=60.0)
    occ.add("op-1", [Obstacle4D("op-1", Point(1550.0, 10.0).buffer(5.0), 90.0, 96.0)])
    checker = TimeChecker(occ, [], 20.0, 50.0, None, with_delta=False)
    p, q = np.array([[1500.0, 0.0]]), np.array([[1800.0, 0.0]])
    plain = FlightTiming(checker, 0.0, band)
    windowed = FlightTiming(checker, 0.0, band, window_s=10.0, margin_s=2.0)
    assert plain.check_legs(p, q, np.array([1500.0]), np.array([1800.0]))[0][0]
    assert not windowed.check_legs(p, q, np.array([1500.0]), np.array([1800.0]))[0][0]
    # ... and the corridor of that flight does meet the volume (the windowed check is the right one)
    airspace = simple_airspace(vertiports={"A": (-1900.0, 0.0), "B": (1900.0, 0.0)})
    route = Planner(airspace, PlannerParams(along_track_tolerance_m=40.0)).plan(
        (0.0, 0.0), (1900.0, 0.0), 0.0, SPEED
    )
    obs = [Obstacle4D("op-1", Point(1550.0, 10.0).buffer(5.0), 90.0, 96.0)]
    assert _corridor_conflicts(route, 20.0, obs, WINDOWED)
    # the first leg from 0 m: only the first window's corridor holds the origin
    origin = FlightTiming(checker, 0.0, band, window_s=10.0, margin_s=2.0)
    assert not origin.occupied_at_departure((0.0, 0.0))


def test_windowed_plans_hold_disjoint_corridors():
    airspace = simple_airspace(
        vertiports={"W": (-1500.0, 0.0), "E": (1500.0, 0.0), "N": (0.0, 1500.0), "S": (0.0, -1500.0)}
    )
    planner = Planner(airspace, WINDOWED)
    v = airspace.vertiports
    occ = OccupancyIndex(bin_s=60.0)
    held: list = []
    pairs = [("W", "E"), ("S", "N"), ("E", "W"), ("N", "S"), ("W", "N"), ("S", "E")]
    for k, (a, b) in enumerate(pairs):
        route = schedule(planner, v[a].xy, v[b].xy, 0.0, 300.0, SPEED, occupancy=occ)
        assert not _corridor_conflicts(route, 40.0, held, WINDOWED), (a, b)
        mine = reservation_obstacles(f"op-{k}", route, 40.0, None, 10.0, 2.0, 10.0)
        occ.add(f"op-{k}", mine)
        held += mine


def test_destination_is_held_after_the_latest_arrival():
    airspace = simple_airspace()
    o, d = airspace.vertiports["W"].xy, airspace.vertiports["E"].xy
    first = Planner(airspace, WINDOWED).plan(o, d, 0.0, SPEED)
    tail = reservation_obstacles("op-1", first, 40.0, None, 10.0, 2.0, 10.0)[-1]
    assert tail.footprint.contains(Point(d))
    assert tail.time_end == pytest.approx(first.eta_late[-1] + 12.0)
    occ = OccupancyIndex(bin_s=60.0)
    # someone hovering at the destination right after our latest arrival blocks the arrival with the tail
    occ.add(
        "op-2", [Obstacle4D("op-2", Point(d).buffer(5.0), first.eta_late[-1] + 5, first.eta_late[-1] + 8)]
    )
    assert Planner(airspace, PlannerParams(separation_m=40.0, along_track_tolerance_m=40.0)).plan(
        o, d, 0.0, SPEED, occupancy=occ
    )
    with pytest.raises(NoRoute):
        Planner(airspace, WINDOWED).plan(o, d, 0.0, SPEED, occupancy=occ)


def test_quick_pass_prefers_a_later_direct_slot_over_a_long_detour():
    airspace = simple_airspace()
    o, d = airspace.vertiports["W"].xy, airspace.vertiports["E"].xy
    occ = OccupancyIndex(bin_s=60.0)
    # a wide wall across the middle from 0 to 130 s: at departure 0 only a long detour gets round it
    occ.add("op-1", [Obstacle4D("op-1", box(-150, -1700, 150, 1200), 0.0, 130.0)])
    planner = Planner(airspace, PlannerParams())
    detour = planner.plan(o, d, 0.0, SPEED, occupancy=occ)
    assert detour.length_m > 1.25 * math.dist(o, d)
    route = schedule(planner, o, d, 0.0, 300.0, SPEED, occupancy=occ)
    assert route.departure > 0.0 and route.length_m < 1.25 * math.dist(o, d)
    # with a window of one slot the second pass still finds the detour
    assert schedule(planner, o, d, 0.0, 0.0, SPEED, occupancy=occ).length_m == pytest.approx(
        detour.length_m, rel=0.05
    )


def test_search_memos_do_not_change_the_result():
    airspace = simple_airspace()
    o, d = airspace.vertiports["W"].xy, airspace.vertiports["E"].xy
    occ = OccupancyIndex(bin_s=60.0)
    occ.add("op-1", [Obstacle4D("op-1", Point(0.0, 0.0).buffer(300.0), 50.0, 150.0)])
    planner = Planner(airspace)
    first = planner.plan(o, d, 0.0, SPEED, occupancy=occ)
    second = planner.plan(o, d, 0.0, SPEED, occupancy=occ)  # memos warm
    planner.clear_goal_cache()
    cold = planner.plan(o, d, 0.0, SPEED, occupancy=occ)
    assert np.array_equal(first.waypoints, second.waypoints)
    assert np.array_equal(first.waypoints, cold.waypoints)


def test_planner_corridor_is_the_reservation_of_its_own_params():
    airspace = simple_airspace()
    o, d = airspace.vertiports["W"].xy, airspace.vertiports["E"].xy
    planner = Planner(airspace, WINDOWED)
    route = planner.plan(o, d, 0.0, SPEED)
    mine = planner.corridor("op-1", route, (60.0, 120.0))
    same = reservation_obstacles("op-1", route, 40.0, (60.0, 120.0), 10.0, 2.0, 10.0)
    assert [(a.time_start, a.time_end) for a in mine] == [(b.time_start, b.time_end) for b in same]
    assert all(a.footprint.equals(b.footprint) for a, b in zip(mine, same, strict=True))
    with pytest.raises(ValueError):
        Planner(airspace).corridor("op-1", route, None)  # plain params hold no corridor


class _Clocks:
    """Stand-in for the scheduler's ``time`` module: CPU and wall clocks advanced by hand (seconds)."""

    def __init__(self) -> None:
        self.cpu = 0.0
        self.wall = 0.0

    def thread_time(self) -> float:
        return self.cpu

    def perf_counter(self) -> float:
        return self.wall


def _budget_request(clocks: _Clocks, cpu_step: float, wall_step: float):
    """A schedule() call whose gate advances the clocks by the given steps per slot asked."""
    schedule_module = importlib.import_module("app.domain.planning.schedule")
    planner = Planner(simple_airspace(), WINDOWED)
    occ = OccupancyIndex(bin_s=60.0)  # something to check in time: a volume far from the route
    occ.add("far", [Obstacle4D("far", Point(0.0, 1800.0).buffer(20.0), 0.0, 10.0)])

    def gate(dep: float, band: tuple[float, float] | None, ends: object) -> str | None:
        clocks.cpu += cpu_step
        clocks.wall += wall_step
        return "pad busy"  # every slot closed: the call runs until its budget ends it

    return lambda: schedule_module.schedule(
        planner, (-1500.0, 0.0), (1500.0, 0.0), 1000.0, 1300.0, SPEED, occupancy=occ, budget_s=1.0, gate=gate
    )


def test_the_scheduler_budget_is_cpu_time_not_wall_time(monkeypatch):
    schedule_module = importlib.import_module("app.domain.planning.schedule")  # (not the function)
    clocks = _Clocks()
    monkeypatch.setattr(schedule_module, "time", clocks)
    # 3 wall seconds per slot but no CPU: a wall budget of 1 s would stop after the first slot; the CPU
    # budget lets every slot be asked (and the wall backstop, 5 x 1 s, after the second)
    with pytest.raises(NoRoute) as exc:
        _budget_request(clocks, cpu_step=0.0, wall_step=3.0)()
    assert "5 s of wall time used up after 2 tries" in exc.value.reason
    clocks.cpu = clocks.wall = 0.0
    with pytest.raises(NoRoute) as exc:  # 0.4 CPU seconds per slot: the 1-s CPU budget ends at the third
        _budget_request(clocks, cpu_step=0.4, wall_step=0.0)()
    assert "1 s (CPU) used up after 3 tries" in exc.value.reason
    clocks.cpu = clocks.wall = 0.0
    with pytest.raises(NoRoute) as exc:  # within both budgets: every slot asked, each closed by the gate
        _budget_request(clocks, cpu_step=0.01, wall_step=0.01)()
    assert "no feasible departure" in exc.value.reason and "pad busy" in exc.value.reason
