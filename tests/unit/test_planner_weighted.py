"""The weighted searches of the scheduler's passes (``PlannerParams.quick_weight``, ``full_weight``):
bounded detours, conflict-free routes, and exact static searches."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from app.domain.airspace import load_scenario
from app.domain.occupancy import Obstacle4D, OccupancyIndex
from app.domain.planning import NoRoute, Planner, PlannerParams, schedule
from tests.unit.planner_helpers import DEMO_PATH, simple_airspace

SPEED = 15.0


@pytest.fixture(scope="module")
def walled():
    """W -> E (3 km) with a 1.8-km wall across the middle held for the whole flight: a 22 % detour."""
    airspace = simple_airspace()
    occ = OccupancyIndex(bin_s=60.0)
    occ.add("op-1", [Obstacle4D("op-1", box(-150, -900, 150, 900), 0.0, 400.0)])
    return airspace, occ, airspace.vertiports["W"].xy, airspace.vertiports["E"].xy


EXACT = PlannerParams(quick_weight=1.0, full_weight=1.0)


@pytest.mark.parametrize("field", ["quick_weight", "full_weight"])
def test_weights_below_one_are_rejected(field):
    with pytest.raises(ValueError, match=field):
        PlannerParams(**{field: 0.9})


def test_weighted_route_is_conflict_free_and_within_the_weight_of_the_exact_one(walled):
    airspace, occ, o, d = walled
    planner = Planner(airspace)
    exact = planner.plan(o, d, 0.0, SPEED, occupancy=occ)
    weighted = planner.plan(o, d, 0.0, SPEED, occupancy=occ, weight=2.0)
    assert planner.still_clear(weighted, occ, None)
    assert exact.length_m > 1.2 * math.dist(o, d)  # the wall forces the detour
    assert exact.length_m - 1e-6 <= weighted.length_m * 1.01  # the exact one is (near) shortest
    assert weighted.length_m <= 2.0 * exact.length_m
    assert weighted.expanded < exact.expanded  # the weight dives toward the goal


def test_weighted_search_keeps_the_detour_limit(walled):
    airspace, occ, o, d = walled
    planner = Planner(airspace)
    with pytest.raises(NoRoute):  # the detour needs 1.22 x the shortest
        planner.plan(o, d, 0.0, SPEED, occupancy=occ, weight=2.0, max_detour_ratio=1.15)
    route = planner.plan(o, d, 0.0, SPEED, occupancy=occ, weight=2.0, max_detour_ratio=1.3)
    assert route.length_m <= 1.3 * math.dist(o, d)


def test_static_searches_ignore_the_weight():
    airspace = load_scenario(DEMO_PATH)
    planner = Planner(airspace)
    ids = sorted(airspace.vertiports)
    for a, b in [(ids[0], ids[-1]), (ids[1], ids[-2]), (ids[-1], ids[0])]:
        o, d = airspace.vertiports[a].xy, airspace.vertiports[b].xy
        exact = planner.plan(o, d, 0.0, SPEED)
        assert np.array_equal(planner.plan(o, d, 0.0, SPEED, weight=3.0).waypoints, exact.waypoints)
        heavy = PlannerParams(quick_weight=3.0, full_weight=3.0)
        sched = schedule(Planner(airspace, heavy), o, d, 0.0, 60.0, SPEED)
        assert np.array_equal(sched.waypoints, exact.waypoints)


def test_scheduler_quick_pass_uses_the_weight(walled):
    airspace, occ, o, d = walled
    exact = schedule(Planner(airspace, EXACT), o, d, 0.0, 0.0, SPEED, occupancy=occ)
    planner = Planner(airspace, PlannerParams(quick_weight=2.0, full_weight=1.0))
    weighted = schedule(planner, o, d, 0.0, 0.0, SPEED, occupancy=occ)
    assert weighted.expanded < exact.expanded
    assert weighted.length_m <= PlannerParams().quick_detour_ratio * math.dist(o, d)


def test_scheduler_second_pass_uses_the_full_weight(walled):
    airspace, occ, o, d = walled
    # one quick expansion: the quick pass fails, the second pass plans the detour
    exact = schedule(
        Planner(airspace, PlannerParams(quick_expansions=1, full_weight=1.0)),
        o,
        d,
        0.0,
        0.0,
        SPEED,
        occupancy=occ,
    )
    planner = Planner(airspace, PlannerParams(quick_expansions=1, full_weight=2.0))
    weighted = schedule(planner, o, d, 0.0, 0.0, SPEED, occupancy=occ)
    assert planner.still_clear(weighted, occ, None)
    assert weighted.expanded < exact.expanded
    assert weighted.length_m <= 2.0 * exact.length_m
