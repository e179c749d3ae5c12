"""Static planning: safety of every returned route, near-optimal length, exact reference, NoRoute."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from shapely.geometry import LineString, Polygon, box

from app.domain.airspace import load_scenario
from app.domain.planning import NoRoute, Planner, PlannerParams, schedule
from tests.unit.planner_helpers import DC_PATH, DEMO_PATH, check_route, simple_airspace, square_ring


@pytest.fixture(scope="module")
def dc():
    airspace = load_scenario(DC_PATH)
    return airspace, Planner(airspace)


@pytest.fixture(scope="module")
def demo():
    airspace = load_scenario(DEMO_PATH)
    return airspace, Planner(airspace)


@pytest.mark.parametrize("which", ["dc", "demo"])
def test_every_pair_is_safe_and_within_one_percent_of_exact(which, request):
    airspace, planner = request.getfixturevalue(which)
    ids = sorted(airspace.vertiports)
    assert len(ids) == 10
    for a, b in itertools.combinations(ids, 2):
        o, d = airspace.vertiports[a].xy, airspace.vertiports[b].xy
        route = planner.plan(o, d, departure=1_000.0, cruise_speed_mps=15.0)
        check_route(route, airspace, planner.params.clearance_m, planner.params.max_turn_rad)
        assert tuple(route.waypoints[0]) == o and tuple(route.waypoints[-1]) == d
        exact = planner.shortest_length(o, d)
        assert math.hypot(d[0] - o[0], d[1] - o[1]) <= exact + 1e-6
        assert exact - 1e-3 <= route.length_m <= 1.01 * exact, (a, b, route.length_m, exact)


def test_paper_route_0_2_length_is_near_the_optimum(dc):
    airspace, planner = dc
    o, d = airspace.vertiports["0"].xy, airspace.vertiports["2"].xy
    # the paper: A* 12.39 km, "an optimum near 10.8 km"
    assert 10_600 < planner.shortest_length(o, d) < 10_900


def test_extreme_vertex_heuristic_gives_safe_routes(dc):
    airspace, _ = dc
    planner = Planner(airspace, PlannerParams(heuristic="extreme_vertex", omega=1.2))
    for a, b in [("0", "2"), ("4", "5"), ("0", "9")]:
        o, d = airspace.vertiports[a].xy, airspace.vertiports[b].xy
        route = planner.plan(o, d, 0.0, 15.0)
        check_route(route, airspace, 50.0, planner.params.max_turn_rad)
        assert route.length_m >= planner.shortest_length(o, d) - 1e-3


def test_shortest_length_matches_geometry_of_a_single_square():
    # one 200 x 200 m square NFZ between W and E, clearance 0: the exact detour runs over two corners
    airspace = simple_airspace(
        [("sq", box(-100, -100, 100, 100), {})], {"W": (-300.0, 0.0), "E": (300.0, 0.0)}
    )
    planner = Planner(airspace, PlannerParams(clearance_m=0.0))
    w, e = np.array(airspace.vertiports["W"].xy), np.array(airspace.vertiports["E"].xy)
    corners = np.asarray(airspace.nfzs[0].polygon.exterior.coords)[:-1]  # in the airspace's own frame
    top = corners[np.argsort(-corners[:, 1])[:2]]
    bottom = corners[np.argsort(corners[:, 1])[:2]]
    candidates = []
    for pair in (top, bottom):
        a, b = sorted(pair, key=lambda c: c[0])
        candidates.append(np.hypot(*(a - w)) + np.hypot(*(b - a)) + np.hypot(*(e - b)))
    expected = min(candidates)
    assert expected == pytest.approx(2 * math.hypot(200, 100) + 200, abs=2.0)
    assert planner.shortest_length(w, e) == pytest.approx(expected, abs=0.05)
    route = planner.plan(w, e, 0.0, 10.0)
    assert expected - 0.05 <= route.length_m <= 1.01 * expected
    assert not LineString(route.waypoints).crosses(airspace.nfzs[0].polygon)


def test_clearance_is_respected_for_larger_values(demo):
    airspace, _ = demo
    planner = Planner(airspace, PlannerParams(clearance_m=150.0))
    for a, b in [("A", "E"), ("B", "I"), ("C", "F")]:
        route = planner.plan(airspace.vertiports[a].xy, airspace.vertiports[b].xy, 0.0, 15.0)
        check_route(route, airspace, 150.0, planner.params.max_turn_rad)


def test_walled_in_vertiport_gives_no_route_without_search():
    wall = square_ring(1200.0, 0.0, 400.0, 250.0)
    airspace = simple_airspace([("wall", wall, {})], {"W": (-1500.0, 0.0), "E": (1200.0, 0.0)})
    planner = Planner(airspace)
    with pytest.raises(NoRoute) as info:
        planner.plan(airspace.vertiports["W"].xy, airspace.vertiports["E"].xy, 0.0, 15.0)
    assert "unreachable" in info.value.reason
    assert info.value.expanded == 0
    with pytest.raises(NoRoute):
        planner.shortest_length(airspace.vertiports["W"].xy, airspace.vertiports["E"].xy)
    with pytest.raises(NoRoute) as sched:
        schedule(planner, airspace.vertiports["W"].xy, airspace.vertiports["E"].xy, 0.0, 300.0, 15.0)
    assert "unreachable" in sched.value.reason


def test_endpoint_inside_an_nfz_is_no_route(demo):
    airspace, planner = demo
    inside = airspace.nfzs[0].polygon.representative_point()
    with pytest.raises(NoRoute) as info:
        planner.plan((inside.x, inside.y), airspace.vertiports["A"].xy, 0.0, 15.0)
    assert "origin" in info.value.reason


def test_bad_inputs_raise_value_error(demo):
    airspace, planner = demo
    o, d = airspace.vertiports["A"].xy, airspace.vertiports["B"].xy
    with pytest.raises(ValueError):
        planner.plan(o, d, 0.0, 0.5)  # not above the speed uncertainty
    with pytest.raises(ValueError):
        planner.plan((math.nan, 0.0), d, 0.0, 15.0)
    with pytest.raises(ValueError):
        planner.plan(o, d, math.inf, 15.0)
    with pytest.raises(ValueError):
        PlannerParams(step_m=-1.0)
    with pytest.raises(ValueError):
        PlannerParams(heuristic="nope")


def test_waypoints_wgs84_round_trip(demo):
    airspace, planner = demo
    route = planner.plan(airspace.vertiports["A"].xy, airspace.vertiports["G"].xy, 0.0, 15.0)
    lonlat = route.waypoints_wgs84(airspace.frame)
    assert len(lonlat) == len(route.waypoints)
    v = airspace.vertiports["A"]
    assert lonlat[0] == pytest.approx([v.lon, v.lat], abs=1e-9)
    back = np.column_stack(airspace.frame.to_local([p[0] for p in lonlat], [p[1] for p in lonlat]))
    assert np.allclose(back, route.waypoints, atol=1e-4)


def test_concave_pocket_exit_respects_turn_limit():
    # a U-shaped NFZ around the origin opening east: the route must leave through the opening
    u = Polygon(
        [
            (-900, -600),
            (400, -600),
            (400, -400),
            (-700, -400),
            (-700, 400),
            (400, 400),
            (400, 600),
            (-900, 600),
        ]
    )
    airspace = simple_airspace([("u", u, {})], {"W": (-300.0, 0.0), "E": (-1700.0, 0.0)})
    planner = Planner(airspace)
    route = planner.plan(airspace.vertiports["W"].xy, airspace.vertiports["E"].xy, 0.0, 15.0)
    check_route(route, airspace, 50.0, planner.params.max_turn_rad)
    assert route.waypoints[:, 0].max() > 400  # went out of the opening
    assert route.length_m <= 1.01 * planner.shortest_length((-300, 0), (-1700, 0))
