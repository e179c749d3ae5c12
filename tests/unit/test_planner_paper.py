"""The paper's A* (``PlannerParams.paper()``): valid routes, no shorter than the improved planner's, built
from arc steps only (no aimed successor, no rope pull), and the paper's g-based merge rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.domain.airspace import load_scenario
from app.domain.planning import Planner, PlannerParams
from app.domain.planning.astar_graph import REFUSED, CellMerge, Nodes, RadiusMerge
from tests.unit.planner_helpers import DC_PATH, check_route

PAIRS = [("0", "2"), ("4", "5"), ("0", "9")]  # three of the paper's Table I routes


@pytest.fixture(scope="module")
def dc():
    airspace = load_scenario(DC_PATH)
    return airspace, Planner(airspace), Planner(airspace, PlannerParams.paper())


def test_paper_params_are_the_papers():
    p = PlannerParams.paper()
    assert (p.variant, p.heuristic, p.omega) == ("paper", "extreme_vertex", 1.2)
    assert math.pi * p.merge_radius_m**2 == pytest.approx(PlannerParams().merge_radius_m ** 2)  # equal area
    assert PlannerParams.paper(merge_radius_m=50.0).merge_radius_m == 50.0
    assert PlannerParams.paper(heuristic="visibility").heuristic == "visibility"
    with pytest.raises(ValueError, match="variant"):
        PlannerParams(variant="fast")


@pytest.mark.parametrize(("a", "b"), PAIRS)
def test_paper_routes_are_valid_and_no_shorter_than_the_improved(dc, a, b):
    airspace, improved, paper = dc
    o, d = airspace.vertiports[a].xy, airspace.vertiports[b].xy
    route = paper.plan(o, d, 0.0, 15.0)
    check_route(route, airspace, paper.params.clearance_m, paper.params.max_turn_rad)
    assert tuple(route.waypoints[0]) == o and tuple(route.waypoints[-1]) == d
    assert route.length_m >= improved.plan(o, d, 0.0, 15.0).length_m - 1e-6
    assert route.length_m >= improved.shortest_length(o, d) - 1e-6
    # arc steps only: every leg is one step r (the last one, to the goal, at most r); no rope-pulled legs
    legs = np.hypot(*np.diff(route.waypoints, axis=0).T)
    assert np.allclose(legs[:-1], paper.params.step_m) and legs[-1] <= paper.params.step_m + 1e-6


def test_the_improved_planner_is_not_restricted_to_arc_steps(dc):
    airspace, improved, _ = dc
    route = improved.plan(airspace.vertiports["0"].xy, airspace.vertiports["2"].xy, 0.0, 15.0)
    assert np.hypot(*np.diff(route.waypoints, axis=0).T).max() > improved.params.step_m + 1.0


def _offer(merge, nodes, x, y, g, h):
    """A successor at (x, y) with cost and length g and an exact h, as the search loop offers it."""
    slot = merge.slot(x, y, False, False, g, g, h, True)
    if slot is not REFUSED:
        merge.keep(slot, nodes.add(x, y, 0.0, g, g, 0, h, True, None), x, y)


def test_paper_merge_compares_g_and_improved_compares_f():
    # an existing node, then a newcomer 50 m away (inside both merge radii) with lower g but higher f
    for merge_cls, replaced in ((RadiusMerge, True), (CellMerge, False)):
        nodes = Nodes(1.0, 0.0)
        merge = merge_cls(nodes, 120.0)
        _offer(merge, nodes, 10.0, 10.0, g=100.0, h=500.0)
        _offer(merge, nodes, 60.0, 10.0, g=90.0, h=600.0)
        assert len(nodes.x) == (2 if replaced else 1), merge_cls.__name__
        assert nodes.alive[0] is (not replaced)


def test_paper_merge_is_euclidean_and_reopens_a_closed_node():
    nodes = Nodes(1.0, 0.0)
    merge = RadiusMerge(nodes, 120.0)
    _offer(merge, nodes, 110.0, 10.0, g=100.0, h=0.0)
    nodes.closed[0] = True
    _offer(merge, nodes, 130.0, 10.0, g=99.0, h=0.0)  # another cell, 20 m away: the same node
    assert not nodes.alive[0] and nodes.alive[1] and not nodes.closed[1]
    _offer(merge, nodes, 130.0, 10.0 + 121.0, g=1.0, h=0.0)  # 121 m away: a node of its own
    assert nodes.alive[1] and nodes.alive[2]
    _offer(merge, nodes, 130.0, 20.0, g=math.nextafter(99.0, 100.0), h=0.0)  # not lower g: dropped
    assert len(nodes.x) == 3
