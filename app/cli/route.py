"""``python -m app route``: plan one route between two vertiports of a scenario.

``python -m app route --airspace FILE --from ID --to ID [--depart ISO8601] [--clearance M] --json``
prints one JSON object (lengths in metres, times RFC 3339 UTC, waypoints [lon, lat] WGS84). With no route
it prints ``{"error": "no_route", "reason": ...}`` and exits 3; bad input exits 2 with a one-line message.
Without ``--airspace`` the project's demo city (scenarios/demo-city.geojson) is used.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from app.cli import add_vertiport_arguments

DEMO_CITY = Path(__file__).resolve().parents[2] / "scenarios" / "demo-city.geojson"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "route",
        help="plan a route between two vertiports",
        description="Plan a conflict-free route between two vertiports of a scenario GeoJSON.",
    )
    p.add_argument("--airspace", default=None, help=f"scenario GeoJSON (default: {DEMO_CITY.name})")
    add_vertiport_arguments(p)
    p.add_argument(
        "--depart", default=None, help="departure time, RFC 3339 / ISO 8601 with zone (default: now)"
    )
    p.add_argument(
        "--clearance", type=float, default=None, help="clearance from NFZs and bounds, metres (50)"
    )
    p.add_argument("--speed", type=float, default=15.0, help="cruise speed, m/s (15)")
    p.add_argument(
        "--heuristic", choices=("visibility", "extreme_vertex"), default="visibility", help="A* heuristic"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from app.cli import CliError
    from app.cli.common import airspace_arg, departure_arg, no_route, vertiport_pair
    from app.domain.airspace import DEFAULT_CLEARANCE_M, format_time
    from app.domain.planning import NoRoute, Planner, PlannerParams

    clearance = DEFAULT_CLEARANCE_M if args.clearance is None else args.clearance
    if not (math.isfinite(clearance) and 0 <= clearance <= 10_000):
        raise CliError("--clearance must be between 0 and 10000 metres")
    if not (math.isfinite(args.speed) and 2.0 < args.speed <= 200.0):
        raise CliError("--speed must be between 2 and 200 m/s")
    departure = time.time() if args.depart is None else departure_arg(args.depart)
    path = Path(args.airspace) if args.airspace else DEMO_CITY
    airspace = airspace_arg(path, clearance)
    origin, dest = vertiport_pair(airspace, args.origin, args.destination)
    try:
        planner = Planner(airspace, PlannerParams(clearance_m=clearance, heuristic=args.heuristic))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    direct = math.hypot(dest.xy[0] - origin.xy[0], dest.xy[1] - origin.xy[1])
    try:
        route = planner.plan(origin.xy, dest.xy, departure, args.speed)
    except NoRoute as exc:
        return no_route(args, origin, dest, exc)
    out = {
        "airspace": airspace.name,
        "from": origin.id,
        "to": dest.id,
        "clearance_m": clearance,
        "cruise_speed_mps": route.cruise_speed_mps,
        "direct_m": round(direct, 2),
        "length_m": round(route.length_m, 2),
        "shortest_m": round(planner.shortest_length(origin.xy, dest.xy), 2),
        "seconds": round(route.seconds, 6),
        "expanded": route.expanded,
        "departure": format_time(route.departure),
        "arrival": format_time(route.arrival),
        "waypoints": [[round(lon, 8), round(lat, 8)] for lon, lat in route.waypoints_wgs84(airspace.frame)],
        "eta": [format_time(t) for t in route.eta],
        "eta_early": [format_time(t) for t in route.eta_early],
        "eta_late": [format_time(t) for t in route.eta_late],
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"{origin.id} -> {dest.id}: {route.length_m / 1000:.3f} km (direct {direct / 1000:.3f} km), "
            f"{len(route.waypoints)} waypoints, {route.expanded} expansions, {route.seconds * 1000:.1f} ms, "
            f"arrival {out['arrival']}"
        )
    return 0
