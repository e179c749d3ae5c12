"""Contracts in batches and contracts at 30 m/s, with BlueSky on the DC map.

* Several contracts flown in one shared BlueSky run (the worker's :class:`BatchingSimulator`, callers in
  their own threads) are the contracts each flies alone, ellipse for ellipse and footprint for footprint
  (same seeds); a contract whose run fails (an unknown aircraft type) fails alone.
* Service contracts at 30 m/s through the planner's corner arcs lie inside their reservation corridors
  (the fleet turns no wider than ``MC_TURN_RADIUS_M``; footprints clipped where the fleet is inside);
  with BlueSky's default 25-degree bank the same fleet leaves the corridor.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely

from app.adapters.batching import BatchingSimulator
from app.adapters.bluesky import BlueSkySimulator, SimulatorError
from app.domain.airspace import load_scenario
from app.domain.contracts.assembly import ContractResult, generate_contract
from app.domain.contracts.check import corridor_violations
from app.domain.contracts.simulation import Simulator
from app.domain.planning import Planner, PlannerParams
from app.services.operations.monte_carlo import default_contract_mode
from app.settings import load_settings
from tests.timeutil import at

REPO = Path(__file__).resolve().parents[2]
DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
SETTINGS = load_settings()
BAND = (SETTINGS.planning.altitude_lower_m, SETTINGS.planning.altitude_upper_m)


@pytest.fixture(scope="module")
def bluesky() -> Iterator[BlueSkySimulator]:
    with BlueSkySimulator(processes=1) as sim:
        sim.wait_ready()
        yield sim


@pytest.fixture(scope="module")
def dc() -> tuple:
    """The DC airspace and a planner with the service's windowed params (as the airspace view builds it)."""
    airspace = load_scenario(DC)
    pl = SETTINGS.planning
    params = PlannerParams(
        clearance_m=50.0,
        separation_m=pl.reservation_width_m,
        speed_uncertainty_mps=pl.speed_uncertainty_mps,
        along_track_tolerance_m=pl.along_track_tolerance_m,
        window_s=pl.window_s,
        window_margin_s=pl.window_margin_s,
        arrival_tail_s=pl.arrival_tail_s,
    )
    return airspace, Planner(airspace, params)


def planned(dc: tuple, pair: str, speed: float) -> tuple:
    airspace, planner = dc
    a, b = pair.split("-")
    route = planner.plan(airspace.vertiport(a).xy, airspace.vertiport(b).xy, at(seconds=3600), speed)
    return route, planner.corridor("op", route, BAND)


def contract(sim: Simulator, dc: tuple, route, corridor, seed: int, **mc: object) -> ContractResult:
    """The service's contract of ``route`` (the worker's call), Monte-Carlo settings changed by ``mc``."""
    mode = default_contract_mode(SETTINGS, seed)
    return generate_contract(
        route,
        dc[0].frame,
        sim,
        replace(mode.settings, **mc),
        window_s=mode.window_s,
        fit_settings=mode.fit,
        altitude_band=BAND,
        until=max(p.time_end for p in corridor),
        corridor=corridor,
        along_track_tolerance_m=mode.along_track_tolerance_m,
    )


def concurrently(sim: Simulator, calls: list) -> list:
    """Each call from its own thread, released together (as concurrent contract jobs); errors returned."""
    start = threading.Barrier(len(calls))

    def run(call):
        start.wait()
        try:
            return call(sim)
        except Exception as exc:
            return exc

    with ThreadPoolExecutor(len(calls)) as pool:
        return list(pool.map(run, calls))


def same_contract(a: ContractResult, b: ContractResult) -> bool:
    if len(a.contract.ovs) != len(b.contract.ovs):
        return False
    for x, y in zip(a.contract.ovs, b.contract.ovs, strict=True):
        if not shapely.equals_exact(x.footprint, y.footprint, tolerance=0.0):
            return False
        if (x.time_start, x.time_end, x.altitude_lower_m, x.altitude_upper_m) != (
            y.time_start,
            y.time_end,
            y.altitude_lower_m,
            y.altitude_upper_m,
        ):
            return False
        if [(e.t, e.mean, e.cov, e.z) for e in x.ellipses] != [(e.t, e.mean, e.cov, e.z) for e in y.ellipses]:
            return False
    return True


def test_contracts_flown_in_one_run_are_the_contracts_flown_alone(bluesky, dc) -> None:
    jobs = [(planned(dc, "4-5", 30.0), 0), (planned(dc, "1-6", 22.0), 1), (planned(dc, "0-9", 15.0), 2)]
    calls = [lambda sim, r=r, c=c, s=s: contract(sim, dc, r, c, s, aircraft=40) for (r, c), s in jobs]
    poisoned = lambda sim: contract(sim, dc, *jobs[0][0], 3, aircraft=40, aircraft_type="NOPE")  # noqa: E731
    alone = [call(bluesky) for call in calls]
    batching = BatchingSimulator(bluesky, max_batch=4, window_s=30.0)
    together = concurrently(batching, [*calls, poisoned])
    batching.close()
    assert batching.sizes[0] == 4  # the four contracts shared the first run
    assert isinstance(together[3], SimulatorError) and "NOPE" in str(together[3])  # failed alone
    for one, shared in zip(alone, together[:3], strict=True):
        assert isinstance(shared, ContractResult)
        assert same_contract(one, shared)
        assert len(shared.contract.ovs) > 5


def test_contracts_at_30_mps_through_arc_turns_lie_inside_their_corridors(bluesky, dc) -> None:
    pairs = ["1-6", "6-8", "7-1"]  # each turns through the planner's 50-m corner arcs (11-deg steps)
    routes = [planned(dc, pair, 30.0) for pair in pairs]
    for route, _ in routes:
        steps = np.diff(np.asarray(route.waypoints), axis=0)
        assert (np.hypot(*steps.T) < 12.0).sum() >= 4  # arc legs of ~10 m
    margin = default_contract_mode(SETTINGS, 0).fit.footprint_margin_m
    calls = [lambda sim, r=r, c=c: contract(sim, dc, r, c, 0) for r, c in routes]
    r16, c16 = routes[0]
    calls.append(lambda sim: contract(sim, dc, r16, c16, 0, turn_radius_m=None))  # BlueSky's 25-deg bank
    batching = BatchingSimulator(bluesky, max_batch=len(calls), window_s=30.0)
    results = concurrently(batching, calls)
    batching.close()
    for pair, res, (_, corridor) in zip(pairs, results, routes, strict=False):
        assert isinstance(res, ContractResult), pair
        assert corridor_violations(res.contract, corridor, margin_m=margin) == [], pair
    wide = corridor_violations(results[-1].contract, c16, margin_m=margin)
    assert any(v.kind == "outside_corridor_space" and v.amount > 20.0 for v in wide)
