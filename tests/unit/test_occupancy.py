"""The time-binned occupancy index and its converters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import LineString, Point, box

from app.domain.occupancy import Obstacle4D, OccupancyIndex, obstacles_from_contract, reservation_obstacles
from app.domain.planning import Planner
from app.domain.volumes import Contract, Ellipse, OperationalVolume
from tests.unit.planner_helpers import simple_airspace


def _obs(owner, t0, t1, x=0.0, alt=(0.0, 100.0)):
    return Obstacle4D(owner, Point(x, 0.0).buffer(50.0), t0, t1, alt[0], alt[1])


def test_add_replace_remove_and_counts():
    idx = OccupancyIndex(bin_s=60.0)
    idx.add("a", [_obs("a", 0, 50), _obs("a", 50, 130)])
    idx.add("b", [_obs("b", 200, 210)])
    assert len(idx) == 3 and idx.owners() == {"a", "b"}
    idx.add("a", [_obs("a", 0, 10)])  # replaces a's obstacles
    assert len(idx) == 2 and len(idx.obstacles("a")) == 1
    idx.remove("a")
    idx.remove("nobody")
    assert len(idx) == 1 and idx.owners() == {"b"}
    idx.clear()
    assert len(idx) == 0 and idx.owners() == set()


def test_time_query_uses_bins_and_exact_overlap():
    idx = OccupancyIndex(bin_s=60.0)
    idx.add("a", [_obs("a", 0, 50)])
    idx.add("b", [_obs("b", 55, 119)])
    idx.add("c", [_obs("c", 500, 600)])
    assert {o.owner for o in idx.query(51, 54)} == set()  # same bin as a and b, overlapping neither
    assert {o.owner for o in idx.query(40, 60)} == {"a", "b"}
    assert {o.owner for o in idx.query(120, 499)} == set()
    assert {o.owner for o in idx.query(0, 1000)} == {"a", "b", "c"}
    assert idx.bins_of(0, 130) == [0, 1]


def test_altitude_band_filters():
    idx = OccupancyIndex()
    idx.add("low", [_obs("low", 0, 100, alt=(0, 100))])
    idx.add("high", [_obs("high", 0, 100, alt=(300, 400))])
    assert {o.owner for o in idx.query(0, 100, altitude_band=(150, 250))} == set()
    assert {o.owner for o in idx.query(0, 100, altitude_band=(50, 350))} == {"low", "high"}


def test_geometry_query_with_distance():
    idx = OccupancyIndex()
    idx.add("near", [_obs("near", 0, 100, x=0.0)])
    idx.add("far", [_obs("far", 0, 100, x=1000.0)])
    line = LineString([(-500, 120), (500, 120)])  # 70 m from "near", far from "far"
    assert {o.owner for o in idx.query_geometry(line, 0, 100)} == set()
    assert {o.owner for o in idx.query_geometry(line, 0, 100, distance_m=80.0)} == {"near"}
    assert {o.owner for o in idx.query_geometry(line, 200, 300, distance_m=80.0)} == set()


def test_unbounded_obstacles_are_always_checked():
    idx = OccupancyIndex()
    idx.add("tfr", [Obstacle4D("tfr", box(0, 0, 10, 10), -math.inf, math.inf)])
    assert [o.owner for o in idx.query(1e9, 1e9 + 1)] == ["tfr"]
    assert len(idx.long_obstacles()) == 1
    idx.remove("tfr")
    assert idx.query(0, 1) == []


def test_obstacle_validation():
    with pytest.raises(ValueError):
        Obstacle4D("x", box(0, 0, 1, 1), 10.0, 5.0)
    with pytest.raises(ValueError):
        Obstacle4D("x", box(0, 0, 1, 1), 0.0, 5.0, 100.0, 50.0)
    with pytest.raises(ValueError):
        OccupancyIndex(bin_s=0)


def test_obstacles_from_contract_take_the_ellipse_nearest_mid_window():
    cov_a = ((100.0, 0.0), (0.0, 100.0))
    cov_b = ((400.0, 0.0), (0.0, 100.0))
    ov = OperationalVolume(
        time_start=0.0,
        time_end=60.0,
        footprint=box(-100, -100, 100, 100),
        altitude_lower_m=50.0,
        altitude_upper_m=150.0,
        ellipses=(Ellipse(0.0, (0.0, 0.0), cov_a, 3.0), Ellipse(31.0, (10.0, 5.0), cov_b, 3.0)),
    )
    bare = OperationalVolume(60.0, 120.0, box(0, 0, 10, 10), 50.0, 150.0)
    obs = obstacles_from_contract("op-9", Contract((ov, bare)))
    assert len(obs) == 2
    assert obs[0].owner == "op-9" and obs[0].mean == (10.0, 5.0) and obs[0].cov == cov_b
    assert (obs[0].time_start, obs[0].time_end, obs[0].altitude_lower_m) == (0.0, 60.0, 50.0)
    assert obs[1].mean is None and obs[1].cov is None


def test_reservation_corridor_contains_the_aircraft_in_every_window():
    airspace = simple_airspace()
    planner = Planner(airspace)
    route = planner.plan(airspace.vertiports["W"].xy, airspace.vertiports["E"].xy, 1000.0, 15.0)
    obs = reservation_obstacles("op-1", route, width_m=30.0, altitude_band=(100.0, 150.0), window_s=60.0)
    assert obs[0].time_start == route.departure
    assert obs[-1].time_end == pytest.approx(route.eta_late[-1])
    assert all(o.altitude_lower_m == 100.0 and o.altitude_upper_m == 150.0 for o in obs)
    line = LineString(route.waypoints)
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route.waypoints, axis=0).T))])
    # an aircraft flying anywhere in the speed band is inside the window's corridor at every time
    for eta in (route.eta_early, route.eta, route.eta_late):
        for t in np.linspace(route.departure, eta[-1], 50):
            pos = line.interpolate(float(np.interp(t, eta, dist)))
            windows = [o for o in obs if o.time_start <= t <= o.time_end]
            assert windows and any(o.footprint.buffer(1e-6).contains(pos) for o in windows)
    with pytest.raises(ValueError):
        reservation_obstacles("op-1", route, width_m=0.0, altitude_band=None)


def test_reservation_blocks_a_later_plan_in_the_same_window():
    airspace = simple_airspace(
        vertiports={"W": (-1500.0, 0.0), "E": (1500.0, 0.0), "N": (0.0, 1500.0), "S": (0.0, -1500.0)}
    )
    planner = Planner(airspace)
    first = planner.plan(airspace.vertiports["W"].xy, airspace.vertiports["E"].xy, 0.0, 15.0)
    idx = OccupancyIndex()
    idx.add("op-1", reservation_obstacles("op-1", first, width_m=30.0, altitude_band=None))
    s, n = airspace.vertiports["S"].xy, airspace.vertiports["N"].xy
    crossing = planner.plan(s, n, 0.0, 15.0, occupancy=idx)
    assert crossing.length_m > math.dist(s, n) + 1.0  # had to avoid the corridor near the crossing point
    free = planner.plan(s, n, 2000.0, 15.0, occupancy=idx)
    assert free.length_m == pytest.approx(math.dist(s, n), abs=1e-6)
