"""``python -m app contract``: plan a route and generate its ellipse-OV contract with BlueSky.

``python -m app contract --airspace FILE --from ID --to ID --depart ISO8601 [--mode paper|sound|service]
[--aircraft N] [--seed S] [--speed M/S] [--altitude M] [--window S] [--no-accuracy] --json`` prints one
JSON object: the route, the ``mode`` and its ``flight_model`` (the contract's promise,
:class:`~app.domain.flight.model.FlightModel`), ``ovs`` (each with ``time_start``/``time_end`` RFC 3339
UTC, ``altitude_lower_m``/``altitude_upper_m``, ``polygon`` as [[lon, lat], ...] WGS84 and
``ellipses``), ``seconds`` (simulate, fit, total) and ``accuracy``: the share of the 1-s positions of an
independent fleet flying the flight model **continuously** (no re-injection) that lie inside a valid
OV. Modes: :mod:`app.domain.contracts.modes` (``service`` reads the settings defaults). Bad input exits
2 with one line on stderr; no route exits 3; a simulator failure exits 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from app.cli import add_vertiport_arguments

EXIT_SIMULATOR = 1


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "contract",
        help="plan a route and generate its OV contract (BlueSky Monte-Carlo)",
        description="Plan a route between two vertiports and generate its ellipse operational volumes.",
    )
    p.add_argument("--airspace", required=True, help="scenario GeoJSON")
    add_vertiport_arguments(p)
    p.add_argument("--depart", required=True, help="departure time, RFC 3339 / ISO 8601 with zone")
    p.add_argument(
        "--mode",
        choices=("paper", "sound", "service"),
        default="paper",
        help="contract mode: paper-faithful, sound (free flight), service (the service's default model)",
    )
    p.add_argument("--aircraft", type=int, default=None, help="Monte-Carlo fleet size N (the mode's)")
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument("--speed", type=float, default=15.0, help="cruise speed for the plan, m/s (15)")
    p.add_argument("--altitude", type=float, default=None, help="cruise altitude, metres W84 (the mode's)")
    p.add_argument("--window", type=float, default=None, help="OV window length, seconds (the mode's)")
    p.add_argument("--no-accuracy", action="store_true", help="skip the accuracy fleet")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def _validate(args: argparse.Namespace) -> None:
    from app.cli import CliError

    if args.aircraft is not None and not 2 <= args.aircraft <= 5000:
        raise CliError("--aircraft must be between 2 and 5000")
    if not 0 <= args.seed < 2**63:
        raise CliError("--seed must be between 0 and 2**63 - 1")
    if not (math.isfinite(args.speed) and 2.0 < args.speed <= 40.0):
        raise CliError("--speed must be between 2 and 40 m/s")
    if args.altitude is not None and not (math.isfinite(args.altitude) and 0.0 <= args.altitude <= 2500.0):
        raise CliError("--altitude must be between 0 and 2500 metres")
    if args.window is not None and not (math.isfinite(args.window) and 1.0 <= args.window <= 3600.0):
        raise CliError("--window must be between 1 and 3600 seconds")


def run(args: argparse.Namespace) -> int:
    from app.cli import CliError
    from app.cli.common import airspace_arg, departure_arg, no_route, vertiport_pair
    from app.domain.airspace import format_time
    from app.domain.contracts.simulation import SimulationError
    from app.domain.planning import NoRoute, Planner

    _validate(args)
    departure = departure_arg(args.depart)
    airspace = airspace_arg(Path(args.airspace))
    origin, dest = vertiport_pair(airspace, args.origin, args.destination)
    try:
        mode = contract_mode(args)
    except SimulationError as exc:
        raise CliError(str(exc)) from None
    settings = mode.settings
    try:
        route = Planner(airspace).plan(origin.xy, dest.xy, departure, args.speed)
    except NoRoute as exc:
        return no_route(args, origin, dest, exc)

    from app.adapters.bluesky import BlueSkySimulator, SimulatorError
    from app.domain.contracts.assembly import generate_contract

    try:
        with BlueSkySimulator(processes=1) as sim:
            result = generate_contract(
                route,
                airspace.frame,
                sim,
                settings,
                window_s=mode.window_s,
                check_accuracy=not args.no_accuracy,
                fit_settings=mode.fit,
                flight_model=mode.model(route.cruise_speed_mps),
                group_size=mode.group_size,
            )
    except SimulatorError as exc:
        print(f"error: simulator failed: {exc}", file=sys.stderr)
        return EXIT_SIMULATOR
    except SimulationError as exc:
        raise CliError(str(exc)) from None

    frame = airspace.frame
    out: dict[str, Any] = {
        "airspace": airspace.name,
        "from": origin.id,
        "to": dest.id,
        "route": {
            "length_m": round(route.length_m, 2),
            "cruise_speed_mps": route.cruise_speed_mps,
            "departure": format_time(route.departure),
            "arrival": format_time(route.arrival),
            "waypoints": [[round(lon, 8), round(lat, 8)] for lon, lat in route.waypoints_wgs84(frame)],
            "eta": [format_time(t) for t in route.eta],
        },
        "settings": {
            "aircraft": settings.aircraft,
            "aircraft_type": settings.aircraft_type,
            "seed": settings.seed,
            "speed_mode": settings.speed_mode,
            "initial_radius_m": settings.initial_radius_m,
            "reinjection_radius_m": settings.reinjection_radius_m,
            "altitude_m": settings.altitude_m,
            "window_s": mode.window_s,
            "reinjection": settings.reinjection,
            "chunk_s": settings.chunk_s,
            "group_size": mode.group_size,
        },
        "mode": mode.name,
        "flight_model": result.contract.flight_model.to_json() if result.contract.flight_model else None,
        "ovs": [ov_json(ov, frame, format_time) for ov in result.contract.ovs],
        "mean_area_km2": round(result.contract.mean_area_m2() / 1e6, 6),
        "seconds": {k: round(v, 4) for k, v in result.seconds.items()},
        "accuracy": result.accuracy,
        "accuracy_test": None
        if args.no_accuracy
        else "continuous flight of an independent fleet of the flight model (another seed, no "
        "re-injection, no teleport"
        + (", schedule keeping" if mode.model(route.cruise_speed_mps).schedule_keeping else ", free flight")
        + ")",
    }
    if args.json:
        print(json.dumps(out))
    else:
        acc = "n/a" if result.accuracy is None else f"{100 * result.accuracy:.3f} %"
        print(
            f"{origin.id} -> {dest.id} ({mode.name} mode): {route.length_m / 1000:.3f} km, {len(out['ovs'])} "
            f"OVs, mean area {out['mean_area_km2']:.4f} km2, {result.seconds['total']:.2f} s, "
            f"continuous-flight accuracy {acc}"
        )
    return 0


def contract_mode(args: argparse.Namespace) -> Any:
    """The :class:`~app.domain.contracts.modes.ContractMode` of ``--mode`` with the CLI's overrides.

    ``service`` is the service's default model, read from the settings defaults (``MC_*``, ``PLANNING_*``;
    the altitude is the middle of the default band).
    """
    from dataclasses import replace

    from app.domain.contracts.modes import paper_mode, sound_mode

    if args.mode == "service":
        from app.services.operations.monte_carlo import default_contract_mode
        from app.settings import load_settings

        mode = default_contract_mode(load_settings(), args.seed)  # what the worker flies for such an intent
    else:
        mode = (paper_mode if args.mode == "paper" else sound_mode)(seed=args.seed)
    over: dict[str, Any] = {}
    if args.aircraft is not None:
        over["aircraft"] = args.aircraft
    if args.altitude is not None:
        over["altitude_m"] = args.altitude
    if over:
        mode = replace(mode, settings=replace(mode.settings, **over))
    if args.window is not None:
        mode = replace(mode, window_s=args.window)
    return mode


def ov_json(ov: Any, frame: Any, format_time: Any) -> dict[str, Any]:
    """One OV as JSON: times RFC 3339, polygon [[lon, lat], ...], ellipses with WGS84 centres."""
    poly = frame.coords_to_wgs84(list(ov.footprint.exterior.coords))
    ellipses = []
    for e in ov.ellipses:
        lon, lat = frame.point_to_wgs84(*e.mean)
        major, minor, angle = e.semi_axes()
        ellipses.append(
            {
                "t": format_time(e.t),
                "center": [round(lon, 8), round(lat, 8)],
                "mean_xy_m": [round(e.mean[0], 3), round(e.mean[1], 3)],
                "cov_m2": [[round(v, 4) for v in row] for row in e.cov],
                "z": round(e.z, 4),
                "semi_axes_m": [round(major, 3), round(minor, 3)],
                "angle_rad": round(angle, 5),
            }
        )
    return {
        "time_start": format_time(ov.time_start),
        "time_end": format_time(ov.time_end),
        "altitude_lower_m": round(ov.altitude_lower_m, 3),
        "altitude_upper_m": round(ov.altitude_upper_m, 3),
        "area_m2": round(ov.footprint.area, 1),
        "polygon": [[round(lon, 8), round(lat, 8)] for lon, lat in poly],
        "ellipses": ellipses,
    }
