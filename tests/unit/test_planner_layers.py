"""Altitude layers in the planner: crossing flights in different layers pass through each other in
cruise, and still meet near a vertiport (the climb band); the corridor's pieces carry their bands."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from shapely.geometry import Point

from app.domain.layers import flight_bands
from app.domain.occupancy import OccupancyIndex, reservation_obstacles
from app.domain.planning import NoRoute, Planner, PlannerParams
from tests.unit.planner_helpers import simple_airspace

SPEED = 15.0
BAND = (60.0, 120.0)
PARAMS = PlannerParams(
    separation_m=40.0, window_s=10.0, window_margin_s=2.0, arrival_tail_s=5.0, along_track_tolerance_m=30.0
)
W, E = (-1500.0, 0.0), (1500.0, 0.0)  # A flies W -> E (course 90: layer 1 of 4, [75, 90] m)


@pytest.fixture(scope="module")
def planner():
    return Planner(simple_airspace(), PARAMS)


def _crossing(planner: Planner, x: float, vicinity_m: float, layers: int):
    """B flies S -> N along x (course 0: layer 0, [60, 75] m) and reaches y = 0 when A, departing at
    t0, does (both at SPEED). Returns (A's plan, or the NoRoute, and A's start, goal, departure)."""
    t0 = time.time() + 600.0
    s, n = (x, -1900.0), (x, 1900.0)
    b_dep = t0 + (x - W[0]) / SPEED - 1900.0 / SPEED
    b_bands = flight_bands(BAND, layers, s, n, vicinity_m)
    b = planner.plan(s, n, b_dep, SPEED)
    occ = OccupancyIndex(bin_s=60.0)
    occ.add("B", planner.corridor("B", b, BAND, b_bands))
    a_bands = flight_bands(BAND, layers, W, E, vicinity_m)
    try:
        a = planner.plan(W, E, t0, SPEED, occupancy=occ, altitude_band=BAND, layers=a_bands)
    except NoRoute as exc:
        a = exc
    return a, occ, a_bands


def _straight(route) -> bool:
    return not isinstance(route, NoRoute) and route.length_m == pytest.approx(math.dist(W, E), abs=1e-6)


def test_layers_let_crossing_flights_plan_straight_through_far_from_vertiports(planner):
    a, occ, bands = _crossing(planner, 0.0, 500.0, layers=4)  # crossing 1.5 km from every endpoint
    assert _straight(a)
    assert planner.still_clear(a, occ, BAND, bands)
    one, _, _ = _crossing(planner, 0.0, 500.0, layers=1)  # one band: B's corridor blocks the line
    assert not _straight(one)


def test_crossings_within_the_vicinity_still_conflict(planner):
    a, _, _ = _crossing(planner, -1000.0, 700.0, layers=4)  # 500 m from A's origin: A climbs there
    assert not _straight(a)
    b, _, _ = _crossing(planner, 0.0, 1600.0, layers=4)  # the same crossing as above, in the vicinity
    assert not _straight(b)


def test_corridor_pieces_carry_the_band_their_legs_were_checked_in(planner):
    bands = flight_bands(BAND, 4, W, E, 500.0, slack_m=3.0)
    route = planner.plan(W, E, time.time() + 600.0, SPEED)
    pieces = planner.corridor("A", route, BAND, bands)
    plain = reservation_obstacles("A", route, 40.0, BAND, 10.0, 2.0, 5.0)
    assert len(pieces) >= len(plain)  # windows cut where the route leaves / enters the vicinity
    kinds = set()
    for o in pieces:
        band = (o.altitude_lower_m, o.altitude_upper_m)
        assert band in (bands.vicinity, bands.cruise)
        kinds.add(band)
        near = bands.geometry_near(o.footprint, extra_m=bands.slack_m)  # footprint within V + slack
        if near:
            assert band == bands.vicinity
    assert kinds == {bands.vicinity, bands.cruise}
    for end in (W, E):  # the pieces at the endpoints hold the climb band
        at = [o for o in pieces if o.footprint.contains(Point(end))]
        assert at and all((o.altitude_lower_m, o.altitude_upper_m) == bands.vicinity for o in at)
    # the same time ranges as without layers (pieces split in space only)
    assert sorted({(o.time_start, o.time_end) for o in pieces}) == sorted(
        {(o.time_start, o.time_end) for o in plain}
    )
    assert np.isfinite([o.altitude_lower_m for o in pieces]).all()


def test_one_layer_keeps_the_corridor_and_the_checks_as_before(planner):
    assert flight_bands(BAND, 1, W, E, 1000.0) is None
    route = planner.plan(W, E, time.time() + 600.0, SPEED)
    a = planner.corridor("A", route, BAND)
    b = planner.corridor("A", route, BAND, None)
    assert [(o.footprint.wkt, o.time_start, o.altitude_lower_m, o.altitude_upper_m) for o in a] == [
        (o.footprint.wkt, o.time_start, o.altitude_lower_m, o.altitude_upper_m) for o in b
    ]
    assert {(o.altitude_lower_m, o.altitude_upper_m) for o in a} == {BAND}
