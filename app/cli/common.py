"""Helpers shared by the ``route`` and ``contract`` sub-commands: argument checks (errors become CliError)
and the no-route answer (exit status 3)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from app.cli import CliError
from app.domain.airspace import (
    DEFAULT_CLEARANCE_M,
    Airspace,
    ScenarioError,
    Vertiport,
    load_scenario,
    parse_time,
)
from app.domain.planning import NoRoute

EXIT_NO_ROUTE = 3


def departure_arg(value: str) -> float:
    """An RFC 3339 ``--depart`` value -> POSIX seconds."""
    try:
        return parse_time(value)
    except ValueError as exc:
        raise CliError(f"--depart: {exc}") from None


def airspace_arg(path: Path, clearance_m: float = DEFAULT_CLEARANCE_M) -> Airspace:
    """Load and validate a scenario file named on the command line."""
    try:
        return load_scenario(path, clearance_m=clearance_m)
    except ScenarioError as exc:
        raise CliError(f"invalid scenario {path}: {exc}") from None


def vertiport_pair(airspace: Airspace, origin_id: str, destination_id: str) -> tuple[Vertiport, Vertiport]:
    """The ``--from`` and ``--to`` vertiports, which must exist and differ."""
    try:
        origin = airspace.vertiport(origin_id)
        dest = airspace.vertiport(destination_id)
    except KeyError as exc:
        raise CliError(str(exc.args[0])) from None
    if origin.id == dest.id:
        raise CliError("--from and --to must be different vertiports")
    return origin, dest


def no_route(args: argparse.Namespace, origin: Vertiport, dest: Vertiport, exc: NoRoute) -> int:
    """Say why there is no route (one JSON object with ``--json``); the exit status, EXIT_NO_ROUTE."""
    if args.json:
        print(json.dumps({"error": "no_route", "reason": exc.reason}))
    else:
        print(f"no route from {origin.id} to {dest.id}: {exc.reason}")
    return EXIT_NO_ROUTE
