"""The OMPL RRT baselines: valid paths in the A*'s free space, checked with shapely."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString, box

from app.domain.planning import Planner
from app.domain.planning.rrt import rrt_plan
from tests.unit.planner_helpers import simple_airspace

WALL = box(-200.0, -1400.0, 200.0, 1400.0)  # a wall between W and E with gaps at the top and bottom


@pytest.fixture(scope="module")
def walled():
    airspace = simple_airspace(nfzs=[("wall", WALL, {})])
    return airspace, Planner(airspace)


@pytest.mark.parametrize("kind", ["rrtconnect", "rrtstar"])
def test_rrt_paths_stay_in_free_space_and_join_the_endpoints(walled, kind):
    airspace, planner = walled
    o, d = airspace.vertiports["W"].xy, airspace.vertiports["E"].xy
    res = rrt_plan(planner.geom, o, d, kind, time_limit_s=0.5, seed=1)
    assert res is not None and res.exact
    assert np.allclose(res.path[0], o) and np.allclose(res.path[-1], d)
    line = LineString(res.path)
    assert not line.intersects(WALL)
    assert WALL.distance(line) >= planner.params.clearance_m - 1e-6
    assert airspace.bounds.contains(line)
    assert res.length_m == pytest.approx(line.length)
    assert res.length_m >= planner.shortest_length(o, d) - 1e-6  # no path beats the exact shortest


def test_rrt_rejects_unknown_planners(walled):
    airspace, planner = walled
    with pytest.raises(ValueError):
        rrt_plan(planner.geom, airspace.vertiports["W"].xy, airspace.vertiports["E"].xy, "prm")
