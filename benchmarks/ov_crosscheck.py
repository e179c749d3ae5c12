"""Cross-check of Table II with code that did not make the contracts: app.verification.flights.

    python benchmarks/ov_crosscheck.py [--seed 1] [--aircraft 100] [--speed 15] [--routes 0-2,6-4,...]

The sound and service contracts of the five paper routes (generated as in benchmarks/ov_table.py) are
published as F3548 Volume4D dicts (WGS84) and flown by the independent verification module: its own
BlueSky driver (0.25-s steps, not the Monte-Carlo adapter), its own geometry (a Lambert azimuthal
equal-area plane, pyproj), a fleet of the contract's flight model flying continuously (take-off uniform
in the model's disc, one speed per aircraft uniform in the model's range): free flight for sound; for
service once with the verification's schedule keeping (tau 30 s, corrected every 10 s: a 1-m/s speed
error lags 30 m, the model's whole tolerance) and once without (which the service model does not
promise: shown to measure what the promise rests on). Prints the share of 1-Hz samples inside a valid
OV of their own contract. Each verification aircraft turns no wider than its contract's stated
``turn_radius_m`` (BlueSky's 25-deg bank when none); ``--speed`` plans and contracts the routes at
another cruise speed (m/s).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.ov_table import DC, ROUTES, service_mode_from_settings  # noqa: E402


def volumes(contract, frame, rfc) -> list[dict]:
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
                "time_start": {"value": rfc(ov.time_start), "format": "RFC3339"},
                "time_end": {"value": rfc(ov.time_end), "format": "RFC3339"},
            }
        )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--aircraft", type=int, default=100, help="verification aircraft per contract")
    ap.add_argument("--speed", type=float, default=15.0, help="cruise speed of every route (m/s)")
    ap.add_argument("--routes", default=",".join(ROUTES), help="vertiport pairs, comma-separated")
    args = ap.parse_args()

    from app.adapters.bluesky import BlueSkySimulator
    from app.domain.airspace import format_time, load_scenario
    from app.domain.contracts.assembly import generate_contracts
    from app.domain.contracts.modes import sound_mode
    from app.domain.planning import Planner
    from app.verification import flights as vf

    airspace = load_scenario(DC)
    frame = airspace.frame
    planner = Planner(airspace)
    departure = float(int(time.time() // 3600) * 3600 + 3600)
    names = args.routes.split(",")
    routes = []
    for name in names:
        a, b = name.split("-")
        routes.append(planner.plan(airspace.vertiport(a).xy, airspace.vertiport(b).xy, departure, args.speed))
    plane = vf.Plane(frame.lon0, frame.lat0)
    modes = {"sound": sound_mode(seed=args.seed), "service": service_mode_from_settings(args.seed)}
    contracts = {}
    with BlueSkySimulator(processes=1) as sim:
        for name, mode in modes.items():
            res = generate_contracts(
                routes,
                frame,
                sim,
                mode.settings,
                window_s=mode.window_s,
                fit_settings=mode.fit,
                flight_model=mode.model(args.speed),
                along_track_tolerance_m=mode.along_track_tolerance_m,
                group_size=mode.group_size,
            )
            contracts[name] = [r.contract for r in res]
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(
        f"seed {args.seed}; {args.aircraft} verification aircraft per contract; cruise {args.speed:g} m/s; "
        f"routes {', '.join(names)}; load average {load} (shared machine)"
    )
    head = f"{'contracts':>8} {'fleet':>24} | " + " ".join(f"{r:>7}" for r in names) + f" | {'all':>7}"
    print(head)
    print("-" * len(head))
    runs = [
        ("sound", "free flight", None),
        ("service", "schedule keeping", 30.0),
        ("service", "free flight", None),
    ]
    for name, label, tau in runs:
        model = contracts[name][0].flight_model
        fleet = vf.FlightModel(
            aircraft_per_contract=args.aircraft,
            spread="uniform",
            initial_radius_m=model.initial_radius_m,
            speed_spread_mps=model.speed_spread_mps,
            schedule_tau_s=tau,
            seed=1000 + args.seed,
        )
        flights = [
            vf.ContractFlight(
                operation_id=f"{name}-{rname}",
                waypoints=np.asarray(route.waypoints_wgs84(frame), dtype=float),
                departure=float(route.departure),
                cruise_speed_mps=(model.speed_min_mps + model.speed_max_mps) / 2.0,
                altitude_m=(model.altitude_lower_m + model.altitude_upper_m) / 2.0,
                volumes=volumes(c, frame, format_time),
                turn_radius_m=c.flight_model.turn_radius_m,
            )
            for rname, route, c in zip(names, routes, contracts[name], strict=True)
        ]
        samples = vf.fly(flights, fleet)
        _, by, _ = vf.samples_outside_own_ov(samples, flights, plane)
        shares = []
        for c, f in enumerate(flights):
            n = int((samples.contract == c).sum())
            shares.append(100.0 * (n - by.get(f.operation_id, 0)) / n)
        total = len(samples.t)
        inside = 100.0 * (total - sum(by.values())) / total
        print(f"{name:>8} {label:>24} | " + " ".join(f"{s:7.3f}" for s in shares) + f" | {inside:7.3f}")
        turns = "BlueSky's 25-deg bank" if model.turn_radius_m is None else f"{model.turn_radius_m:g}-m turns"
        print(f"{'':>8} {'':>24}   fleet: {fleet.describe()}; {turns} (the contract's)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
