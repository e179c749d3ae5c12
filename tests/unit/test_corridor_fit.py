"""Contracts inside their corridors at any cruise speed: footprints clipped to the corridor where the
fleet lies inside (never a sample dropped), and a fleet bank that follows the route's corner arcs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import shapely

from app.domain.contracts.assembly import clip_to_corridor
from app.domain.contracts.check import corridor_violations
from app.domain.contracts.simulation import (
    DEFAULT_BANK_RAD,
    G0_MPS2,
    MonteCarloSettings,
    SimulationError,
    SimulationJob,
    Traces,
)
from app.domain.geo import LocalFrame
from app.domain.occupancy import Obstacle4D
from app.domain.volumes import Contract, OperationalVolume

CORRIDOR = [Obstacle4D("op", shapely.box(0.0, -54.0, 1000.0, 54.0), 0.0, 100.0, 60.0, 120.0)]


def traces(offset_m: float) -> Traces:
    """Ten aircraft flying east along y = ``offset_m`` +- 5 m for 10 s (1-s samples)."""
    t = np.arange(0.0, 11.0)
    x = 50.0 + 10.0 * t[:, None] + np.zeros((1, 10))
    y = offset_m + np.linspace(-5.0, 5.0, 10)[None, :] + np.zeros((len(t), 1))
    shape = x.shape
    return Traces(
        t=t,
        x=x,
        y=y,
        alt=np.full(shape, 90.0),
        active=np.ones(shape, dtype=np.int64),
        tas=np.full(shape, 10.0),
        chunk=np.zeros(len(t), dtype=np.int64),
    )


def ov(footprint) -> Contract:
    return Contract((OperationalVolume(0.0, 10.0, footprint, 60.0, 120.0),))


def test_an_ellipse_tail_past_the_corridor_is_clipped_when_the_fleet_is_inside() -> None:
    fleet = traces(40.0)  # 35-45 m off the centre line of a 54-m corridor
    wide = shapely.box(40.0, 20.0, 160.0, 62.0)  # the fitted footprint reaches 8 m past the corridor
    assert corridor_violations(ov(wide), CORRIDOR) != []
    clipped = clip_to_corridor(ov(wide), fleet, 0.0, CORRIDOR)
    assert corridor_violations(clipped, CORRIDOR) == []
    fp = clipped.ovs[0].footprint
    assert shapely.intersects_xy(fp, fleet.x.ravel(), fleet.y.ravel()).all()  # every sample kept
    assert fp.area < wide.area


def test_a_fleet_outside_the_corridor_keeps_its_footprint_for_the_check_to_refuse() -> None:
    fleet = traces(52.0)  # up to 57 m off: 3 m outside the corridor
    wide = shapely.box(40.0, 30.0, 160.0, 70.0)
    same = clip_to_corridor(ov(wide), fleet, 0.0, CORRIDOR)
    assert same.ovs[0].footprint.equals(wide)
    assert corridor_violations(same, CORRIDOR) != []


def test_a_footprint_the_corridor_covers_is_kept_vertex_for_vertex() -> None:
    # Footprints like the assembly's (a hull grown by a margin) well inside the corridor, fleet inside:
    # nothing to clip, so each is kept as it is, not replaced by its re-noded intersection (for some
    # of these, an area smaller by ~1e-13 m2 of rounding).
    rng = np.random.default_rng(0)
    for _ in range(8):
        pts = np.column_stack([rng.uniform(45.0, 155.0, 40), rng.uniform(30.3, 49.7, 40)])
        fp = shapely.convex_hull(shapely.multipoints(pts)).buffer(1.0, quad_segs=4)
        assert clip_to_corridor(ov(fp), traces(40.0), 0.0, CORRIDOR).ovs[0].footprint is fp


def test_an_ov_no_corridor_piece_spans_is_left_alone() -> None:
    late = [Obstacle4D("op", CORRIDOR[0].footprint, 5.0, 100.0)]
    wide = shapely.box(40.0, 20.0, 160.0, 62.0)
    assert clip_to_corridor(ov(wide), traces(40.0), 0.0, late).ovs[0].footprint.equals(wide)


@dataclass(frozen=True, eq=False)
class Route:
    waypoints: np.ndarray
    departure: float
    cruise_speed_mps: float


def job(turn_radius_m: float | None, cruise: float) -> SimulationJob:
    route = Route(np.array([[0.0, 0.0], [900.0, 0.0]]), 0.0, cruise)
    settings = MonteCarloSettings(speed_mode="cruise", turn_radius_m=turn_radius_m)
    return SimulationJob.from_route(route, LocalFrame(-77.0, 38.9), settings)


def test_the_fleet_banks_enough_for_its_turn_radius_at_its_fastest_speed() -> None:
    assert job(None, 30.0).bank_rad() == DEFAULT_BANK_RAD  # BlueSky's default: 197 m at 30 m/s
    bank = job(45.0, 30.0).bank_rad()
    assert 31.0**2 / (G0_MPS2 * np.tan(bank)) == pytest.approx(45.0)  # cruise + 1 m/s spread
    assert job(45.0, 10.0).bank_rad() == DEFAULT_BANK_RAD  # slow: 25 deg already turns tighter
    with pytest.raises(SimulationError, match="turn_radius_m"):
        MonteCarloSettings(turn_radius_m=0.0)
