"""Contract modes, the continuous accuracy fleet, resampling re-injection, schedule keeping, groups."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from app.domain.contracts.accuracy import continuous_settings, contract_accuracy
from app.domain.contracts.fitting import FitSettings
from app.domain.contracts.footprint import build_contract
from app.domain.contracts.modes import paper_mode, service_mode, sound_mode
from app.domain.contracts.reinjection import reinject, schedule_speeds
from app.domain.contracts.sample_fits import fit_progress_groups, fit_samples
from app.domain.contracts.simulation import (
    ARRIVED,
    FleetState,
    MonteCarloSettings,
    SimulationError,
    SimulationJob,
    Traces,
)
from tests.sim_helpers import FRAME, HandRoute, hand_job


def _service():
    mc = MonteCarloSettings(
        aircraft=50,
        seed=3,
        altitude_m=90.0,
        speed_mode="cruise",
        speed_spread_mps=1.0,
        initial_radius_m=30.0,
        chunk_s=20.0,
    )
    return service_mode(
        mc, window_s=10.0, window_margin_s=2.0, footprint_margin_m=3.0, along_track_tolerance_m=30.0
    )


def test_every_mode_declares_its_flight_model() -> None:
    paper, sound, svc = paper_mode(), sound_mode(), _service()
    p, s, v = paper.model(15.0), sound.model(15.0), svc.model(12.0)
    assert (p.name, p.speed_min_mps, p.speed_max_mps, p.schedule_keeping, p.window_s) == (
        "paper",
        13.0,
        17.0,
        False,
        60.0,
    )
    assert (s.speed_min_mps, s.speed_max_mps, s.initial_radius_m, s.schedule_keeping) == (
        13.0,
        17.0,
        30.0,
        False,
    )
    assert paper.settings.reinjection == "groups" and sound.settings.reinjection == "resample"
    assert (v.speed_min_mps, v.speed_max_mps, v.schedule_keeping, v.along_track_tolerance_m) == (
        11.0,
        13.0,
        True,
        30.0,
    )
    assert v.window_s == 10.0 and svc.settings.anchored and not paper.settings.anchored


def test_the_accuracy_fleet_flies_the_model_not_the_monte_carlo() -> None:
    sound = sound_mode(seed=4)
    acc = continuous_settings(sound.model(15.0), sound.settings)
    assert acc.reinjection == "none" and acc.seed != sound.settings.seed and not acc.stratified
    assert acc.speed_bounds(15.0) == (13.0, 17.0) and acc.schedule_keeping_tau_s is None
    assert acc.position_noise_m == 0 and acc.speed_noise_mps == 0 and not acc.anchored
    svc = _service()
    acc = continuous_settings(svc.model(12.0), svc.settings)
    assert acc.schedule_keeping_tau_s is not None and acc.speed_bounds(12.0) == (11.0, 13.0)
    assert acc.altitude_m == 90.0


def test_no_reinjection_leaves_the_fleet_alone_and_resampling_keeps_its_spread() -> None:
    job = hand_job([[0, 0], [2000, 0], [2000, 2000]], reinjection="resample", reinjection_radius_m=2.0)
    rng = np.random.default_rng(1)
    xy = np.column_stack([np.linspace(100, 1900, 50), np.zeros(50)])
    state = FleetState(xy, np.ones(50, dtype=np.int64), np.linspace(13, 17, 50))
    new = reinject(job, state, rng, time_s=60.0)
    assert np.array_equal(new.speed, state.speed)  # every aircraft keeps its own speed
    assert np.hypot(*(new.xy - xy).T).max() <= 2.0 + 1e-9  # ... and its position, within the disc
    assert np.ptp(new.xy[:, 0]) > 1700  # the along-track spread is kept, not collapsed to a centre
    groups = reinject(hand_job([[0, 0], [2000, 0], [2000, 2000]]), state, rng, time_s=60.0)
    assert np.ptp(groups.xy[:, 0]) <= 30.0 + 1e-9  # the paper's rule: one 15-m disc around the centroid
    none = hand_job([[0, 0], [2000, 0]], reinjection="none")
    assert reinject(none, state, rng, time_s=60.0) is state
    with pytest.raises(SimulationError):
        MonteCarloSettings(reinjection="teleport")


def test_schedule_keeping_commands_pull_towards_the_schedule() -> None:
    job = hand_job(
        [[0, 0], [3000, 0]], speed_mode="cruise", schedule_keeping_tau_s=10.0, schedule_max_mps=2.0
    )
    xy = np.array([[280.0, 0.0], [300.0, 0.0], [320.0, 0.0], [100.0, 0.0]])
    st = FleetState(xy, np.ones(4, dtype=np.int64), np.array([15.0, 14.5, 15.0, 15.0]))
    v = schedule_speeds(job, st, 20.0)  # schedule: 15 m/s x 20 s = 300 m
    np.testing.assert_allclose(v, [17.0, 14.5, 13.0, 17.0])  # +2, 0, -2, clipped at +2
    free = hand_job([[0, 0], [3000, 0]])
    np.testing.assert_array_equal(schedule_speeds(free, st, 20.0), st.speed)


def _strung_out_traces(n: int = 120, seconds: int = 120) -> tuple[Traces, SimulationJob]:
    """A free-flying fleet (13-17 m/s, no re-injection) on an L-shaped route: strung out over its bend."""
    job = hand_job([[0, 0], [1000, 0], [1000, 3000]])
    v = np.linspace(13, 17, n)
    t = np.arange(seconds + 1, dtype=float)
    s = v[None, :] * t[:, None] + 1.0
    x = np.minimum(s, 1000.0)
    y = np.maximum(s - 1000.0, 0.0)
    active = np.where(s < 1000.0, 1, 2).astype(np.int64)
    tr = Traces(t, x, y, np.full(x.shape, 120.0), active, np.tile(v, (len(t), 1)), (t // 60).astype(int))
    return tr, job


def test_progress_groups_follow_a_bend_where_one_ellipse_spans_it() -> None:
    tr, job = _strung_out_traces()
    fs = FitSettings()
    fits = fit_samples(tr, 0.0, fs, seed=1)
    whole = build_contract(tr, 0.0, fits, 60.0, 5.0)
    groups = fit_progress_groups(tr, job, 0.0, fs, seed=1, group_size=15)
    assert {g.k for g in groups} == set(range(len(tr.t)))
    chained = build_contract(tr, 0.0, fits, 60.0, 5.0, groups=groups)
    assert contract_accuracy(chained, tr, 0.0) == 1.0  # every flown position is covered
    # strung out over the bend, one ellipse per sample spans the corner: the chain is far smaller there
    assert chained.ovs[-1].footprint.area < 0.2 * whole.ovs[-1].footprint.area
    corner = shapely.Point(950.0, 50.0)  # inside the bend, 50 m from both legs
    assert whole.ovs[-1].footprint.contains(corner) and not chained.ovs[-1].footprint.contains(corner)


def test_route_free_settings_are_validated() -> None:
    with pytest.raises(SimulationError):
        MonteCarloSettings(speed_range_mps=(17.0, 13.0))
    with pytest.raises(SimulationError):
        MonteCarloSettings(schedule_keeping_tau_s=0.0)
    assert MonteCarloSettings(speed_range_mps=(12.0, 14.0)).speed_bounds(30.0) == (12.0, 14.0)
    job = SimulationJob.from_route(
        HandRoute(np.array([[0.0, 0.0], [500.0, 0.0]])), FRAME, MonteCarloSettings()
    )
    assert ARRIVED not in job.progress(np.array([[10.0, 0.0]]), np.array([1]))
