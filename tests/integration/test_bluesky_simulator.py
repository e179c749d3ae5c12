"""The BlueSky simulator adapter and end-to-end contracts with the real (headless) BlueSky.

One simulator (one worker process, BlueSky initialised once, ~5 s) is shared by the session; each
test flies short hand-made routes so that it takes a second or two.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from app.adapters.bluesky import BlueSkySimulator, SimulatorError
from app.domain.contracts.assembly import generate_contract, generate_contracts
from app.domain.contracts.footprint import ellipse_vertices
from app.domain.contracts.modes import paper_mode, sound_mode
from app.domain.contracts.simulation import ARRIVED, MonteCarloSettings, SimulationJob, Simulator, Wind
from app.domain.flight.model import FlightModel
from tests.sim_helpers import FRAME, HandRoute
from tests.timeutil import at, iso, iso_ms

DEPART = at(hours=2)  # POSIX s, on a whole minute

pytestmark = pytest.mark.bluesky

SETTINGS = MonteCarloSettings(aircraft=40, chunk_s=30.0)


DOGLEG = HandRoute(np.array([[0.0, 0.0], [600.0, 0.0], [600.0, 500.0]]))
STRAIGHT = HandRoute(np.array([[0.0, 0.0], [0.0, 900.0]]))
LONG = HandRoute(np.array([[0.0, 0.0], [1500.0, 0.0], [1500.0, 1500.0], [3000.0, 1500.0]]))


@pytest.fixture(scope="session")
def simulator() -> Iterator[BlueSkySimulator]:
    # The default cache dir ($UAM_CACHE_DIR or ~/.cache/uam-bluesky) keeps BlueSky's nav cache between
    # sessions; a fresh directory costs ~15 s more to build it.
    with BlueSkySimulator(processes=1) as sim:
        sim.wait_ready()
        yield sim


def test_fleet_flies_the_route_and_arrives(simulator: BlueSkySimulator) -> None:
    assert isinstance(simulator, Simulator)
    job = SimulationJob.from_route(DOGLEG, FRAME, SETTINGS)
    (tr,) = simulator.simulate([job])
    assert tr.x.shape == (len(tr.t), 40) and np.all(np.diff(tr.t) == 1.0)
    assert tr.t[-1] <= job.duration_limit_s()
    assert np.all(tr.active[-1] == ARRIVED)  # everyone passed the last waypoint
    assert set(np.unique(tr.active[0])) == {1}
    assert {1, 2}.issubset(set(np.unique(tr.active)))
    start = np.hypot(tr.x[0], tr.y[0])
    assert start.max() <= 30.0 + 1e-6  # the initial-uncertainty disc
    # speeds from the paper's range while flying; near the route all the time
    fly = tr.flying
    assert tr.tas[fly].min() >= 13.0 - 1e-6 and tr.tas[fly].max() <= 17.0 + 1e-6
    off_leg1 = np.abs(tr.y[fly & (tr.active == 1)])
    assert off_leg1.max() < 40.0
    # the fleet's centre moves at the mean speed (15 m/s) along the first leg
    k = 20
    assert np.mean(tr.x[k]) == pytest.approx(15.0 * k, abs=15.0)
    np.testing.assert_allclose(np.mean(tr.alt[fly]), SETTINGS.altitude_m, atol=1.0)


def test_fixed_seed_reproduces_the_contract_bit_for_bit(simulator: BlueSkySimulator) -> None:
    a = generate_contract(STRAIGHT, FRAME, simulator, SETTINGS, window_s=30.0)
    b = generate_contract(STRAIGHT, FRAME, simulator, SETTINGS, window_s=30.0)
    assert [ov.ellipses for ov in a.contract.ovs] == [ov.ellipses for ov in b.contract.ovs]
    assert [ov.footprint.wkb for ov in a.contract.ovs] == [ov.footprint.wkb for ov in b.contract.ovs]
    c = generate_contract(STRAIGHT, FRAME, simulator, replace(SETTINGS, seed=1), window_s=30.0)
    assert [ov.ellipses for ov in a.contract.ovs] != [ov.ellipses for ov in c.contract.ovs]
    assert set(a.seconds) == {"simulate", "fit", "total"} and a.accuracy is None


def test_contract_volumes_contain_their_ellipses_and_a_continuous_fleet(simulator: BlueSkySimulator) -> None:
    res = generate_contract(
        DOGLEG, FRAME, simulator, replace(SETTINGS, aircraft=60), check_accuracy=True, keep_traces=True
    )
    c = res.contract
    assert c.flight_model is not None and c.flight_model.speed_min_mps == 13.0
    assert len(c.ovs) >= 2 and c.ovs[0].time_start == DOGLEG.departure
    for prev, ov in zip(c.ovs, c.ovs[1:], strict=False):
        assert prev.time_end - ov.time_start == pytest.approx(4.0)  # 2-s time margin on both sides
    for ov in c.ovs:
        fp = ov.footprint.buffer(1e-6)
        for verts in ellipse_vertices(ov.ellipses):
            assert fp.contains_properly(type(fp)(verts)) or fp.contains(type(fp)(verts))
        assert ov.altitude_lower_m < SETTINGS.altitude_m < ov.altitude_upper_m
    # the accuracy fleet flew continuously: one speed each, no jump (no re-injection, no teleport)
    acc = res.accuracy_traces
    assert acc is not None and res.accuracy is not None
    fly = acc.flying[1:] & acc.flying[:-1]
    step = np.hypot(np.diff(acc.x, axis=0), np.diff(acc.y, axis=0))[fly]
    assert step.max() <= 17.0 * 1.01 and step.max() > 13.0
    spread = np.ptp(np.where(acc.flying[0], acc.tas[5], np.nan)[acc.flying[5]])
    assert spread > 2.0  # speeds are not redrawn towards the mean: the fleet keeps its 13-17 m/s spread
    for i in range(acc.x.shape[1]):
        v = acc.tas[acc.flying[:, i] & (acc.t > 5.0), i]
        assert np.ptp(v) < 0.05  # one speed per aircraft for the whole flight


def test_sound_mode_contains_a_continuous_free_flight(simulator: BlueSkySimulator) -> None:
    mode = sound_mode(aircraft=60, seed=2)
    res = generate_contract(
        LONG,
        FRAME,
        simulator,
        mode.settings,
        window_s=mode.window_s,
        fit_settings=mode.fit,
        check_accuracy=True,
        flight_model=mode.model(15.0),
        group_size=mode.group_size,
    )
    assert res.contract.flight_model == mode.model(15.0)
    assert res.accuracy is not None and res.accuracy >= 0.995
    paper = paper_mode(aircraft=60, seed=2)
    faithful = generate_contract(
        LONG, FRAME, simulator, paper.settings, fit_settings=paper.fit, check_accuracy=True
    )
    assert faithful.accuracy is not None and faithful.accuracy < res.accuracy


def test_schedule_keeping_fleet_holds_the_schedule(simulator: BlueSkySimulator) -> None:
    keep = replace(
        SETTINGS,
        speed_mode="cruise",
        reinjection="none",
        schedule_keeping_tau_s=10.0,
        initial_radius_m=0.0,
        stratified=False,
    )
    job = SimulationJob.from_route(LONG, FRAME, keep)
    free = SimulationJob.from_route(LONG, FRAME, replace(keep, schedule_keeping_tau_s=None))
    a, b = simulator.simulate([job, free])
    k = int(np.flatnonzero(a.t == 120.0)[0])
    lag = [
        np.abs(j.progress(np.column_stack([tr.x[k], tr.y[k]]), tr.active[k]) - 15.0 * 120.0).max()
        for j, tr in ((job, a), (free, b))
    ]
    assert lag[0] < 15.0 < lag[1]  # kept: steady lag <= 1 m/s x 10 s; free: up to 1 m/s x 120 s


def test_batched_contracts_match_their_single_runs(simulator: BlueSkySimulator) -> None:
    both = generate_contracts([STRAIGHT, DOGLEG], FRAME, simulator, SETTINGS, window_s=30.0)
    alone = generate_contract(DOGLEG, FRAME, simulator, SETTINGS, window_s=30.0)
    assert [ov.ellipses for ov in both[1].contract.ovs] == [ov.ellipses for ov in alone.contract.ovs]
    assert len(both[0].contract.ovs) >= 2


def test_unknown_aircraft_type_is_an_error(simulator: BlueSkySimulator) -> None:
    job = SimulationJob.from_route(STRAIGHT, FRAME, replace(SETTINGS, aircraft_type="NOPE"))
    with pytest.raises(SimulatorError, match="unknown aircraft type"):
        simulator.simulate([job])
    # the worker survives and serves the next run
    (tr,) = simulator.simulate([SimulationJob.from_route(STRAIGHT, FRAME, SETTINGS)])
    assert np.all(tr.active[-1] == ARRIVED)


def test_contract_cli_prints_the_contract_as_json() -> None:
    repo = Path(__file__).resolve().parents[2]
    dc = repo / ".." / "shared" / "scenarios" / "washington-dc.geojson"
    cmd = [sys.executable, "-m", "app", "contract", "--airspace", str(dc), "--from", "4", "--to", "5"]
    cmd += ["--depart", iso(DEPART), "--mode", "service", "--aircraft", "30", "--seed", "3", "--json"]
    proc = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["route"]["length_m"] > 8000 and out["route"]["departure"] == iso_ms(DEPART)
    assert set(out["seconds"]) == {"simulate", "fit", "total"} and 0.99 <= out["accuracy"] <= 1.0
    model = FlightModel.from_json(out["flight_model"])
    assert out["mode"] == "service" and model.schedule_keeping and model.along_track_tolerance_m == 30.0
    assert (model.speed_min_mps, model.speed_max_mps, model.window_s) == (14.0, 16.0, 10.0)
    assert "continuous" in out["accuracy_test"]
    ovs = out["ovs"]
    assert len(ovs) >= 50 and ovs[0]["time_start"] == iso_ms(DEPART)
    for ov in ovs:
        assert ov["altitude_lower_m"] < 90.0 < ov["altitude_upper_m"]
        poly = Polygon(ov["polygon"])
        assert poly.is_valid and ov["ellipses"]
        centres = [e["center"] for e in ov["ellipses"]]
        assert all(poly.contains(Point(c)) for c in centres)
        assert -77.2 < poly.centroid.x < -76.9 and 38.8 < poly.centroid.y < 39.0


def test_wind_and_turbulence_runs_are_seeded(simulator: BlueSkySimulator) -> None:
    windy = replace(SETTINGS, wind=Wind(from_deg=0.0, speed_mps=5.0), turbulence=True)
    job = SimulationJob.from_route(DOGLEG, FRAME, windy)
    (a,) = simulator.simulate([job])
    (b,) = simulator.simulate([job])
    (calm,) = simulator.simulate([SimulationJob.from_route(DOGLEG, FRAME, SETTINGS)])
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.y, b.y)
    assert np.all(a.active[-1] == ARRIVED)
    # the northerly wind slows the northbound second leg: the windy fleet arrives later
    assert a.t[-1] > calm.t[-1]
