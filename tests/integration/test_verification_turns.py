"""The independent verification fleet flies a contract's stated turn radius (BlueSky, DC map).

A service contract at 30 m/s through the planner's 50-m corner arcs states ``turn_radius_m`` (the
Monte-Carlo's ``MC_TURN_RADIUS_M``). The verification fleet (its own BlueSky driver, continuous flight,
its own spread and schedule keeper) flown with that radius stays >= 99.5 % inside the contract's own
OVs; the same fleet with BlueSky's 25-degree bank (a 197-m turn at 30 m/s) cuts the arcs and does not.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.adapters.bluesky import BlueSkySimulator
from app.domain.airspace import format_time, load_scenario
from app.domain.contracts.assembly import generate_contract
from app.domain.planning import Planner, PlannerParams
from app.services.operations.monte_carlo import default_contract_mode
from app.settings import load_settings
from app.verification import flights as vf
from tests.timeutil import at

pytestmark = pytest.mark.bluesky

REPO = Path(__file__).resolve().parents[2]
DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
SETTINGS = load_settings()
BAND = (SETTINGS.planning.altitude_lower_m, SETTINGS.planning.altitude_upper_m)
SPEED = 30.0


def published(contract, frame) -> list[dict]:
    """The contract's OVs as F3548 Volume4D dicts (WGS84), as the service publishes them."""
    out = []
    for ov in contract.ovs:
        ring = list(frame.geometry_to_wgs84(ov.footprint).exterior.coords)[:-1]
        out.append(
            {
                "volume": {
                    "outline_polygon": {"vertices": [{"lng": x, "lat": y} for x, y in ring]},
                    "altitude_lower": {"value": ov.altitude_lower_m, "reference": "W84", "units": "M"},
                    "altitude_upper": {"value": ov.altitude_upper_m, "reference": "W84", "units": "M"},
                },
                "time_start": {"value": format_time(ov.time_start), "format": "RFC3339"},
                "time_end": {"value": format_time(ov.time_end), "format": "RFC3339"},
            }
        )
    return out


def test_a_30_mps_contract_holds_its_verification_fleet_only_with_the_stated_turn_radius() -> None:
    airspace = load_scenario(DC)
    pl = SETTINGS.planning
    planner = Planner(
        airspace,
        PlannerParams(
            clearance_m=50.0,
            separation_m=pl.reservation_width_m,
            speed_uncertainty_mps=pl.speed_uncertainty_mps,
            along_track_tolerance_m=pl.along_track_tolerance_m,
            window_s=pl.window_s,
            window_margin_s=pl.window_margin_s,
            arrival_tail_s=pl.arrival_tail_s,
        ),
    )
    route = planner.plan(airspace.vertiport("1").xy, airspace.vertiport("6").xy, at(seconds=3600), SPEED)
    steps = np.diff(np.asarray(route.waypoints), axis=0)
    assert (np.hypot(*steps.T) < 12.0).sum() >= 4  # it turns through arcs of ~10-m legs
    corridor = planner.corridor("op", route, BAND)
    mode = default_contract_mode(SETTINGS, 0)
    with BlueSkySimulator(processes=1) as sim:
        res = generate_contract(
            route,
            airspace.frame,
            sim,
            mode.settings,
            window_s=mode.window_s,
            fit_settings=mode.fit,
            altitude_band=BAND,
            until=max(p.time_end for p in corridor),
            corridor=corridor,
            along_track_tolerance_m=mode.along_track_tolerance_m,
        )
    model = res.contract.flight_model
    assert model is not None and model.turn_radius_m == SETTINGS.monte_carlo.turn_radius_m == 45.0
    stated = vf.ContractFlight(
        operation_id="stated",
        waypoints=np.asarray(route.waypoints_wgs84(airspace.frame), dtype=float),
        departure=float(route.departure),
        cruise_speed_mps=model.nominal_speed_mps,
        altitude_m=(model.altitude_lower_m + model.altitude_upper_m) / 2.0,
        volumes=published(res.contract, airspace.frame),
        turn_radius_m=model.turn_radius_m,
    )
    wide = replace(stated, operation_id="25-deg bank", turn_radius_m=None)
    fleet = vf.FlightModel(
        aircraft_per_contract=40,
        spread="uniform",
        initial_radius_m=model.initial_radius_m,
        speed_spread_mps=model.speed_spread_mps,
        schedule_tau_s=30.0,  # the cross-check's keeper: corrected every 10 s, as harsh as the promise
        seed=11,
    )
    flights = [stated, wide]
    samples = vf.fly(flights, fleet)
    assert samples.unfinished == 0
    _, by, _ = vf.samples_outside_own_ov(
        samples, flights, vf.Plane(airspace.frame.lon0, airspace.frame.lat0)
    )
    share = {}
    for c, f in enumerate(flights):
        n = int((samples.contract == c).sum())
        assert n > 40 * 100
        share[f.operation_id] = 1.0 - by.get(f.operation_id, 0) / n
    assert share["stated"] >= 0.995, share
    assert share["25-deg bank"] < 0.98, share
