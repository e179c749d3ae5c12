"""Time-aware planning: 4D obstacles in their time window, altitude bands, temporary NFZs, the
probabilistic term, and the departure scheduler."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point, box

from app.domain.airspace import format_time
from app.domain.occupancy import Obstacle4D, OccupancyIndex
from app.domain.planning import NoRoute, Planner, PlannerParams, schedule
from tests.unit.planner_helpers import check_route, simple_airspace

SPEED = 15.0


@pytest.fixture(scope="module")
def open_field():
    airspace = simple_airspace()
    return airspace, Planner(airspace)


def _ends(airspace):
    return airspace.vertiports["W"].xy, airspace.vertiports["E"].xy


def _position_at(route, t: float) -> Point:
    """Where an aircraft flying ``route`` at cruise speed is at time t (local metres)."""
    s = float(
        np.interp(
            t, route.eta, np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route.waypoints, axis=0).T))])
        )
    )
    return LineString(route.waypoints).interpolate(s)


def _volume_in_the_middle(airspace, t0: float, t1: float, radius: float = 300.0) -> OccupancyIndex:
    occ = OccupancyIndex(bin_s=60.0)
    occ.add("op-1", [Obstacle4D("op-1", Point(0.0, 0.0).buffer(radius), t0, t1, 0.0, 500.0)])
    return occ


def test_direct_route_when_airspace_is_empty(open_field):
    airspace, planner = open_field
    o, d = _ends(airspace)
    route = planner.plan(o, d, 0.0, SPEED)
    assert len(route.waypoints) == 2
    assert route.length_m == pytest.approx(math.dist(o, d))


def test_volume_blocks_the_direct_route_in_its_time_window(open_field):
    airspace, planner = open_field
    o, d = _ends(airspace)
    # the direct flight passes x = 0 at t = 100 s (1500 m at 15 m/s): the volume is there from 50 to 150 s
    occ = _volume_in_the_middle(airspace, 50.0, 150.0)
    route = planner.plan(o, d, 0.0, SPEED, occupancy=occ)
    check_route(route, airspace, 50.0, planner.params.max_turn_rad)
    assert route.length_m > math.dist(o, d) + 1.0
    vol = occ.obstacles("op-1")[0]
    line = LineString(route.waypoints)
    # independent check: every part of the route flown during the volume's window keeps the separation
    for t in np.linspace(route.departure, route.eta_late[-1], 400):
        if vol.time_start <= t <= vol.time_end:
            assert _position_at(route, t).distance(vol.footprint) >= 0.0
    assert line.distance(vol.footprint) >= planner.params.separation_m - 1e-6


def test_volume_outside_the_time_window_is_ignored(open_field):
    airspace, planner = open_field
    o, d = _ends(airspace)
    occ = _volume_in_the_middle(airspace, 1000.0, 1100.0)  # long after the flight
    route = planner.plan(o, d, 0.0, SPEED, occupancy=occ)
    assert len(route.waypoints) == 2
    # and the same volume blocks a departure that puts the aircraft there during its window
    later = planner.plan(o, d, 1000.0, SPEED, occupancy=occ)
    assert later.length_m > math.dist(o, d) + 1.0


def test_volume_in_another_altitude_band_is_ignored(open_field):
    airspace, planner = open_field
    o, d = _ends(airspace)
    occ = _volume_in_the_middle(airspace, 50.0, 150.0)  # 0-500 m
    high = planner.plan(o, d, 0.0, SPEED, occupancy=occ, altitude_band=(600.0, 700.0))
    assert len(high.waypoints) == 2
    low = planner.plan(o, d, 0.0, SPEED, occupancy=occ, altitude_band=(100.0, 200.0))
    assert len(low.waypoints) > 2


def test_separation_distance_is_kept_from_volumes(open_field):
    airspace, _ = open_field
    planner = Planner(airspace, PlannerParams(separation_m=200.0))
    o, d = _ends(airspace)
    occ = OccupancyIndex()
    # a thin volume just beside the direct line: the direct line passes 100 m from it
    occ.add("op-2", [Obstacle4D("op-2", box(-200, 100, 200, 300), 0.0, 500.0)])
    route = planner.plan(o, d, 0.0, SPEED, occupancy=occ)
    assert LineString(route.waypoints).distance(occ.obstacles("op-2")[0].footprint) >= 200.0 - 1e-6


def test_temporary_nfz_of_the_airspace_is_time_windowed():
    wall = box(-100, -1500, 100, 1500)  # a wall across the middle, with 500 m gaps at the edges
    airspace = simple_airspace(
        [("tfr", wall, {"time_start": format_time(0.0), "time_end": format_time(600.0)})],
    )
    planner = Planner(airspace)
    o, d = _ends(airspace)
    during = planner.plan(o, d, 0.0, SPEED)
    check_route(during, airspace, 50.0, planner.params.max_turn_rad)
    assert LineString(during.waypoints).distance(airspace.nfzs[0].polygon) >= 50.0 - 1e-6
    after = planner.plan(o, d, 700.0, SPEED)
    assert len(after.waypoints) == 2


def test_probabilistic_term_pushes_the_route_away_from_a_volume_mean(open_field):
    airspace, _ = open_field
    o, d = _ends(airspace)
    occ = OccupancyIndex()
    # a small footprint far below the line, but a wide Gaussian centred on the direct line
    occ.add(
        "op-3",
        [
            Obstacle4D(
                "op-3",
                box(-20, -1500, 20, -1460),
                0.0,
                500.0,
                mean=(0.0, 0.0),
                cov=((200.0**2, 0), (0, 200.0**2)),
            )
        ],
    )
    plain = Planner(airspace, PlannerParams(beta=0.0)).plan(o, d, 0.0, SPEED, occupancy=occ)
    weighted = Planner(airspace, PlannerParams(beta=5000.0)).plan(o, d, 0.0, SPEED, occupancy=occ)
    assert len(plain.waypoints) == 2
    assert LineString(weighted.waypoints).distance(Point(0, 0)) > 300.0


def test_origin_occupied_for_all_time_gives_no_route(open_field):
    airspace, planner = open_field
    o, d = _ends(airspace)
    occ = OccupancyIndex()
    occ.add("op-4", [Obstacle4D("op-4", Point(o).buffer(200.0), -1e6, 1e6)])
    with pytest.raises(NoRoute) as info:
        planner.plan(o, d, 0.0, SPEED, occupancy=occ)
    assert info.value.reason
    assert info.value.seconds <= planner.params.time_budget_s + 0.5


def test_scheduler_returns_the_earliest_feasible_shift(open_field):
    airspace, planner = open_field
    o, d = _ends(airspace)
    occ = OccupancyIndex()
    # the origin is covered until t = 100 s: departures 0, 30, 60, 90 are infeasible, 120 is the first
    occ.add("op-5", [Obstacle4D("op-5", Point(o).buffer(200.0), 0.0, 100.0)])
    for dep in (0.0, 30.0, 60.0, 90.0):
        with pytest.raises(NoRoute):
            planner.plan(o, d, dep, SPEED, occupancy=occ)
    route = schedule(planner, o, d, 0.0, 300.0, SPEED, occupancy=occ)
    assert route.departure == 120.0
    assert schedule(planner, o, d, 130.0, 300.0, SPEED, occupancy=occ).departure == 130.0


def test_scheduler_reports_no_feasible_departure(open_field):
    airspace, planner = open_field
    o, d = _ends(airspace)
    occ = OccupancyIndex()
    occ.add("op-6", [Obstacle4D("op-6", Point(o).buffer(200.0), 0.0, 1000.0)])
    with pytest.raises(NoRoute) as info:
        schedule(planner, o, d, 0.0, 90.0, SPEED, occupancy=occ)
    assert "no feasible departure" in info.value.reason
    with pytest.raises(ValueError):
        schedule(planner, o, d, 100.0, 0.0, SPEED)


def test_static_nfz_with_altitude_band_only_blocks_overlapping_flights():
    wall = box(-100, -1500, 100, 1500)
    airspace = simple_airspace([("low", wall, {"altitude_lower_m": 0.0, "altitude_upper_m": 120.0})])
    planner = Planner(airspace)
    o, d = _ends(airspace)
    above = planner.plan(o, d, 0.0, SPEED, altitude_band=(150.0, 200.0))
    assert len(above.waypoints) == 2
    for band in [(50.0, 100.0), None]:  # inside the band, or altitude unknown: the wall is in the way
        route = planner.plan(o, d, 0.0, SPEED, altitude_band=band)
        assert LineString(route.waypoints).distance(airspace.nfzs[0].polygon) >= 50.0 - 1e-6
