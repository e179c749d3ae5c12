"""Planner.still_clear: a route planned against one picture of the airspace, re-checked against a later
one (the contract job searches without the airspace lock and re-checks under it before storing)."""

from __future__ import annotations

import pytest
from shapely.geometry import Point, box

from app.domain.airspace import NoFlyZone
from app.domain.occupancy import Obstacle4D, OccupancyIndex
from app.domain.planning import Planner
from tests.unit.planner_helpers import FRAME, simple_airspace

SPEED = 15.0  # m/s: the direct 3-km flight W -> E passes x = 0 at t = 100 s


@pytest.fixture(scope="module")
def field():
    airspace = simple_airspace()
    planner = Planner(airspace)
    o, d = airspace.vertiports["W"].xy, airspace.vertiports["E"].xy
    return airspace, planner, planner.plan(o, d, 0.0, SPEED)


def _middle(t0: float, t1: float, lo: float = 0.0, hi: float = 500.0) -> OccupancyIndex:
    occ = OccupancyIndex(bin_s=60.0)
    occ.add("other", [Obstacle4D("other", Point(0.0, 0.0).buffer(200.0), t0, t1, lo, hi)])
    return occ


def test_a_route_is_still_clear_against_the_picture_it_was_planned_in(field):
    airspace, planner, route = field
    assert planner.still_clear(route, None, None)
    occ = _middle(50.0, 150.0)
    detour = planner.plan(route.waypoints[0], route.waypoints[-1], 0.0, SPEED, occupancy=occ)
    assert len(detour.waypoints) > 2
    assert planner.still_clear(detour, occ, None)  # the check plan() ended with, passed again


def test_a_volume_committed_since_on_the_route_in_its_time_window_fails_it(field):
    _, planner, route = field
    assert not planner.still_clear(route, _middle(50.0, 150.0), None)


@pytest.mark.parametrize(
    ("occ", "band"),
    [(_middle(400.0, 500.0), None), (_middle(50.0, 150.0, 300.0, 400.0), (50.0, 120.0))],
    ids=["after-the-flight", "above-the-band"],
)
def test_a_volume_elsewhere_in_time_or_altitude_leaves_it_clear(field, occ, band):
    _, planner, route = field
    assert planner.still_clear(route, occ, band)


@pytest.mark.parametrize(("t0", "t1", "clear"), [(0.0, 600.0, False), (700.0, 900.0, True)])
def test_a_constraint_posted_since_fails_it_only_while_active(field, t0, t1, clear):
    airspace, _, route = field
    wall = box(-100, -300, 100, 300)
    zone = NoFlyZone("c", "closure", wall, FRAME.geometry_to_wgs84(wall), time_start=t0, time_end=t1)
    later = Planner(airspace.with_nfzs([zone]))  # the view's planner after the constraint synced
    assert later.still_clear(route, None, None) is clear


def test_a_new_static_nfz_over_an_endpoint_fails_it(field):
    airspace, _, route = field
    x, y = route.waypoints[-1]
    pad = box(x - 60, y - 60, x + 60, y + 60)
    later = Planner(airspace.with_nfzs([NoFlyZone("n", "pad", pad, FRAME.geometry_to_wgs84(pad))]))
    assert not later.still_clear(route, None, None)
