"""An intent resolved against the airspace of the view: endpoints, validation, altitude band, request.

Frames: the planner's local metres; WGS84 lon/lat for the endpoints as given; times POSIX s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from shapely.geometry import Point

from app.domain.airspace import Airspace
from app.services.context import ServiceContext
from app.services.errors import InvalidInput
from app.services.operations.layers import flight_bands
from app.services.operations.monte_carlo import mc_defaults
from app.services.operations.planning import PlanRequest
from app.services.records.operations import Endpoint, Intent

Resolved = tuple[str | None, tuple[float, float], tuple[float, float]]


def resolve_endpoint(airspace: Airspace, ep: Endpoint, which: str) -> Resolved:
    """(vertiport id or None, local xy in metres, WGS84 lon/lat) of an origin or destination."""
    if ep.vertiport is not None:
        try:
            v = airspace.vertiport(ep.vertiport)
        except KeyError as exc:
            raise InvalidInput(f"{which}: {exc.args[0]}") from None
        return v.id, v.xy, (v.lon, v.lat)
    if ep.lon is None or ep.lat is None:
        raise InvalidInput(f"{which}: give a vertiport id or lon/lat")
    xy = airspace.frame.point_to_local(ep.lon, ep.lat)
    pt = Point(xy)
    if not airspace.bounds.contains(pt):
        raise InvalidInput(f"{which}: ({ep.lon}, {ep.lat}) lies outside the operational bounds")
    for z in airspace.static_nfzs:
        if z.polygon.contains(pt):
            raise InvalidInput(f"{which}: ({ep.lon}, {ep.lat}) lies inside no-fly zone {z.id!r}")
    return None, xy, (ep.lon, ep.lat)


def validate_intent(intent: Intent, ctx: ServiceContext) -> list[str]:
    problems = []
    if not intent.latest_departure >= intent.earliest_departure:
        problems.append("latest_departure must not be before earliest_departure")
    now = time.time()
    if intent.latest_departure < now:  # input limits (issue 5)
        problems.append("latest_departure is in the past")
    horizon_days = ctx.settings.limits.max_plan_horizon_days
    if intent.latest_departure > now + horizon_days * 86400.0:  # F3548 OiMaxPlanHorizonDays
        problems.append(
            f"latest_departure is more than {horizon_days:g} days ahead (the plan horizon, "
            "LIMITS_MAX_PLAN_HORIZON_DAYS)"
        )
    if not 0.5 <= intent.cruise_speed_mps <= 100.0:
        problems.append("cruise_speed_mps must be between 0.5 and 100 m/s")
    lo, hi = altitude_band(intent, ctx)
    if not lo < hi:
        problems.append("altitude_lower_m must be below altitude_upper_m")
    return problems


def altitude_band(intent: Intent, ctx: ServiceContext) -> tuple[float, float]:
    p = ctx.settings.planning
    lo = p.altitude_lower_m if intent.altitude_lower_m is None else intent.altitude_lower_m
    hi = p.altitude_upper_m if intent.altitude_upper_m is None else intent.altitude_upper_m
    return float(lo), float(hi)


@dataclass(frozen=True)
class Flight:
    """An intent resolved against one airspace: endpoints, Monte-Carlo settings, the request (with the
    altitude band)."""

    origin: Resolved
    destination: Resolved
    monte_carlo: dict[str, Any]
    aircraft_type: str
    request: PlanRequest


def resolve(ctx: ServiceContext, intent: Intent) -> Flight:
    """The intent against the view's airspace; 422 with every problem found."""
    airspace = ctx.view.airspace
    problems = validate_intent(intent, ctx)
    origin = dest = None
    try:
        origin = resolve_endpoint(airspace, intent.origin, "origin")
    except InvalidInput as exc:
        problems.append(exc.detail)
    try:
        dest = resolve_endpoint(airspace, intent.destination, "destination")
    except InvalidInput as exc:
        problems.append(exc.detail)
    if origin is not None and dest is not None and same_place(origin, dest):
        problems.append("destination: the same place as the origin (a trip needs two distinct endpoints)")
    if problems or origin is None or dest is None:
        raise InvalidInput("invalid intent", problems)
    own = intent.altitude_lower_m is not None or intent.altitude_upper_m is not None
    frame = airspace.frame  # the layer by the course between the endpoints' lon/lat (as re-plans see it)
    layers = flight_bands(ctx.settings, own, frame.point_to_local(*origin[2]), frame.point_to_local(*dest[2]))
    band = altitude_band(intent, ctx) if layers is None else layers.envelope
    mc = {**mc_defaults(ctx.settings), **intent.monte_carlo}
    aircraft_type = intent.aircraft_type or mc.get("aircraft_type") or ctx.settings.monte_carlo.aircraft_type
    req = PlanRequest(
        origin_xy=origin[1],
        destination_xy=dest[1],
        earliest_departure=intent.earliest_departure,
        latest_departure=intent.latest_departure,
        cruise_speed_mps=intent.cruise_speed_mps,
        altitude_band=band,
        origin_ref=origin[0],
        destination_ref=dest[0],
        layers=layers,
    )
    return Flight(origin, dest, mc, str(aircraft_type), req)


MIN_TRIP_M = 1.0  # endpoints closer than this (local metres) are one place


def same_place(origin: Resolved, dest: Resolved) -> bool:
    """True when two resolved endpoints (see :func:`resolve_endpoint`) are one vertiport or point."""
    if origin[0] is not None and origin[0] == dest[0]:
        return True
    (x0, y0), (x1, y1) = origin[1], dest[1]
    return bool(((x1 - x0) ** 2 + (y1 - y0) ** 2) ** 0.5 < MIN_TRIP_M)
