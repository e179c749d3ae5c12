"""The Monte-Carlo's schedule anchor and the polyline it flies (no BlueSky)."""

from __future__ import annotations

import numpy as np
import pytest

from app.domain.contracts.reinjection import reinject, schedule_shift
from app.domain.contracts.simulation import ARRIVED, FleetState, MonteCarloSettings, SimulationJob
from tests.sim_helpers import hand_job


def _job(points, **kw) -> SimulationJob:
    return hand_job(points, **{"speed_mode": "cruise", **kw})


def test_anchor_defaults_to_the_speed_mode():
    assert MonteCarloSettings(speed_mode="cruise").anchored
    assert not MonteCarloSettings(speed_mode="paper").anchored  # the paper's centroid rule
    assert MonteCarloSettings(speed_mode="paper", schedule_anchor=True).anchored
    assert not MonteCarloSettings(speed_mode="cruise", schedule_anchor=False).anchored


def _fleet_on_x_axis(centre_x: float, n: int = 100, seed: int = 0) -> FleetState:
    rng = np.random.default_rng(seed)
    x = centre_x + rng.uniform(-40.0, 40.0, n)
    x += centre_x - x.mean()  # mean exactly centre_x
    y = rng.uniform(-3.0, 3.0, n) + 2.0
    return FleetState(np.column_stack([x, y]), np.ones(n, dtype=np.int64), np.full(n, 15.0))


def test_progress_is_the_unclipped_projection_on_the_active_leg() -> None:
    job = _job([[0, 0], [1000, 0], [1000, 500]])
    xy = np.array([[-20.0, 5.0], [400.0, -7.0], [995.0, 100.0], [0.0, 0.0]])
    got = job.progress(xy, np.array([1, 1, 2, ARRIVED]))
    np.testing.assert_allclose(got, [-20.0, 400.0, 1100.0, 1500.0])
    assert job.schedule_m(60.0) == pytest.approx(900.0)


def test_reinjection_moves_the_fleet_mean_onto_the_schedule() -> None:
    job = _job([[0, 0], [4000, 0]], reinjection_radius_m=15.0)
    state = _fleet_on_x_axis(900.0 + 25.0)  # 25 m ahead of cruise x 60 s
    assert schedule_shift(job, state, 60.0) == pytest.approx(-25.0)
    anchored = reinject(job, state, np.random.default_rng(1), time_s=60.0)
    free = reinject(job, state, np.random.default_rng(1))
    # stratified disc: the spawn mean is the centre to well under a metre
    assert anchored.xy[:, 0].mean() == pytest.approx(900.0, abs=1.0)
    assert free.xy[:, 0].mean() == pytest.approx(925.0, abs=1.0)
    # the shift is along track only: same disc, same cross-track offsets
    np.testing.assert_allclose(anchored.xy[:, 0] - free.xy[:, 0], -25.0)
    np.testing.assert_allclose(anchored.xy[:, 1], free.xy[:, 1])
    # the paper's rule (no anchor) when switched off
    off = _job([[0, 0], [4000, 0]], schedule_anchor=False)
    assert schedule_shift(off, state, 60.0) == 0.0
    assert reinject(off, state, np.random.default_rng(1), time_s=60.0).xy[:, 0].mean() == pytest.approx(
        925.0, abs=1.0
    )


def test_anchor_keeps_groups_on_their_legs_and_stops_near_the_end() -> None:
    job = _job([[0, 0], [1000, 0], [1000, 1000]], reinjection_radius_m=10.0)
    rng = np.random.default_rng(2)
    # 60 aircraft before the corner (to waypoint 1), 40 after it (to waypoint 2): mean progress 1000 m
    xy = np.vstack(
        [
            np.column_stack([rng.uniform(960, 990, 60), rng.uniform(-2, 2, 60)]),
            np.column_stack([rng.uniform(-2, 2, 40) + 1000, rng.uniform(10, 40, 40)]),
        ]
    )
    active = np.array([1] * 60 + [2] * 40)
    state = FleetState(xy, active, np.full(100, 15.0))
    t = (job.progress(xy, active).mean() - 12.0) / 15.0  # the fleet is 12 m ahead of the schedule
    new = reinject(job, state, np.random.default_rng(3), time_s=t)
    assert np.unique(new.active).tolist() == [1, 2]
    assert new.xy[new.active == 1][:, 0].max() <= 999.0 + 1e-9  # nobody beyond its waypoint
    moved = new.xy[new.active == 2][:, 1].mean() - xy[active == 2][:, 1].mean()
    assert moved == pytest.approx(-12.0, abs=1.5)
    # no anchor once someone has arrived, or when the schedule is past the destination
    parked = FleetState(xy, np.where(np.arange(100) == 0, ARRIVED, active), state.speed)
    assert schedule_shift(job, parked, t) == 0.0
    assert schedule_shift(job, state, 2000.0 / 15.0 + 1.0) == 0.0


def test_the_fleet_flies_the_published_polyline_short_legs_included() -> None:
    # a corner arc of 10-m legs (as the planner's buffered NFZ corners give) stays as published
    arc = [[1000 + 50 * np.sin(a), 50 - 50 * np.cos(a)] for a in np.radians([11, 22, 33, 44])]
    wp = np.array([[0, 0], [1000, 0], *arc, [1000 + 50 * np.sin(np.radians(44)) + 700, 800]])
    job = _job(np.vstack([wp[:2], [[1000, 0]], wp[2:]]))  # plus a repeated point, which is dropped
    np.testing.assert_allclose(job.waypoints_xy, wp)
    assert job.leg_len.min() < 10.0
