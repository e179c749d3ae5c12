"""The planner against an optimality reference that is not the planner (pyvisgraph, same obstacles)."""

from __future__ import annotations

import itertools
import math

import pytest
from shapely.geometry import box

from app.domain.planning import Planner, PlannerParams
from app.verification.optimum import ReferenceOptimum
from tests.unit.planner_helpers import simple_airspace

NFZS = [
    ("A", box(-900, -700, -400, 900), {}),
    ("B", box(100, -1200, 500, 300), {}),
    ("C", box(700, 200, 1200, 1500), {}),
]
VPS = {"W": (-1500.0, 0.0), "E": (1500.0, 0.0), "N": (0.0, 1500.0), "S": (-200.0, -1500.0)}


@pytest.fixture(scope="module")
def world():
    airspace = simple_airspace(NFZS, VPS)
    planner = Planner(airspace, PlannerParams(quad_segs=2))
    ref = ReferenceOptimum(planner.geom.obstacles, planner.geom.free)
    return airspace, planner, ref


def test_the_planners_exact_length_matches_an_independent_visibility_graph(world) -> None:
    airspace, planner, ref = world
    for a, b in itertools.combinations(sorted(VPS), 2):
        o, d = airspace.vertiport(a).xy, airspace.vertiport(b).xy
        path = ref.path(o, d)
        assert path.inside_free, (a, b)
        assert math.dist(o, d) <= path.length_m
        # the planner's corners sit a hair outside the buffered obstacles: equal to 1e-4
        assert planner.shortest_length(o, d) == pytest.approx(path.length_m, rel=1e-4), (a, b)


def test_planned_routes_are_no_shorter_than_the_reference_and_near_it(world) -> None:
    airspace, planner, ref = world
    for a, b in itertools.combinations(sorted(VPS), 2):
        o, d = airspace.vertiport(a).xy, airspace.vertiport(b).xy
        best = ref.length(o, d)
        route = planner.plan(o, d, 2e9, 15.0)
        assert best * (1 - 1e-4) <= route.length_m <= best * 1.05, (a, b, route.length_m, best)


def test_the_reference_detours_around_a_wall() -> None:
    ref = ReferenceOptimum([box(-10, -100, 10, 100)])
    path = ref.path((-50, 0), (50, 0))
    assert path.length_m == pytest.approx(2 * math.hypot(40, 100) + 20, rel=1e-9)
    assert path.inside_free is None


def test_a_reference_path_outside_the_bounds_is_flagged() -> None:
    # a wall from beyond the southern bound to 1800 m north: inside the bounds the only way is north of
    # it; the reference knows obstacles only, so its path passes south, outside, and says so
    airspace = simple_airspace(
        [("wall", box(-200, -2100, 200, 1800), {})], {"W": (-1500.0, -1500.0), "E": (1500.0, -1500.0)}
    )
    planner = Planner(airspace, PlannerParams(quad_segs=2))
    ref = ReferenceOptimum(planner.geom.obstacles, planner.geom.free)
    o, d = airspace.vertiport("W").xy, airspace.vertiport("E").xy
    path = ref.path(o, d)
    assert path.inside_free is False and min(y for _, y in path.points) < -2000.0
    assert path.length_m < planner.shortest_length(o, d)  # shorter only by leaving the airspace
