"""Input limits: validators for API models and a request-body size limit (ASGI middleware).

Each check raises :class:`LimitError` (a ``ValueError``), so inside a pydantic validator it becomes a
422 validation error, and raised from a handler or use case the API maps it to a 4xx problem+json
(``status`` 422, or 413 for a body over the limit). Limits follow ASTM F3548-21 where it has one:

* polygons: 3 to ``LIMITS_MAX_VERTICES`` = 10,000 vertices (F3548 OiMaxVertices), valid WGS84 lon/lat,
  no duplicate vertices, no self-intersection, non-zero area, area at most ``LIMITS_MAX_AREA_KM2``;
* times: ``time_end`` after ``time_start``, not in the past, and the start at most
  ``LIMITS_MAX_PLAN_HORIZON_DAYS`` = 30 days ahead (F3548 OiMaxPlanHorizonDays);
* altitudes: metres W84 within F3548's range [-8000, 100000], ``altitude_lower`` below ``altitude_upper``;
* bodies: at most ``LIMITS_MAX_BODY_BYTES``.

Units: degrees (lon/lat), metres, POSIX seconds, km^2 for areas (geodesic, on the WGS84 ellipsoid).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from typing import Annotated, Any

from pydantic import AfterValidator, Field
from pyproj import Geod
from shapely.geometry import Polygon
from shapely.validation import explain_validity

from app.api.errors import PROBLEM, problem_body
from app.settings import F3548_MAX_VERTICES, F3548_PLAN_HORIZON_DAYS
from app.settings import LimitSettings as LimitSettings  # re-exported: the limits API

ALTITUDE_MIN_M = -8000.0  # F3548-21 OpenAPI Altitude.value bounds (metres W84)
ALTITUDE_MAX_M = 100000.0

_GEOD = Geod(ellps="WGS84")


class LimitError(ValueError):
    """An input beyond a limit; ``field`` names the offending input (dotted path), when known."""

    status = 422

    def __init__(self, detail: str, field: str | None = None) -> None:
        super().__init__(f"{field}: {detail}" if field else detail)
        self.detail = detail
        self.field = field


def _where(field: str | None, sub: str) -> str:
    return f"{field}.{sub}" if field else sub


def check_lon_lat(lon: float, lat: float, field: str | None = None) -> None:
    """Finite WGS84 longitude in [-180, 180] and latitude in [-90, 90] (degrees)."""
    if not (isinstance(lon, int | float) and isinstance(lat, int | float)) or isinstance(lon, bool):
        raise LimitError("longitude and latitude must be numbers", field)
    if not (math.isfinite(lon) and math.isfinite(lat)):
        raise LimitError("longitude and latitude must be finite", field)
    if not -180.0 <= lon <= 180.0:
        raise LimitError(f"longitude {lon} is out of range [-180, 180]", field)
    if not -90.0 <= lat <= 90.0:
        raise LimitError(f"latitude {lat} is out of range [-90, 90]", field)


def check_polygon(
    vertices: Sequence[Sequence[float]],
    max_vertices: int = F3548_MAX_VERTICES,
    max_area_km2: float | None = None,
    field: str | None = None,
) -> Polygon:
    """A valid simple polygon from (lon, lat) vertices (degrees); returns it as a lon/lat Polygon.

    A closing vertex equal to the first is accepted (GeoJSON style) and not counted.
    """
    pts = [tuple(v) for v in vertices]
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]
    if len(pts) < 3:
        raise LimitError(f"a polygon needs at least 3 distinct vertices, got {len(pts)}", field)
    if len(pts) > max_vertices:
        raise LimitError(f"a polygon may have at most {max_vertices} vertices, got {len(pts)}", field)
    for i, p in enumerate(pts):
        if len(p) != 2:
            raise LimitError("each vertex must be [lon, lat]", _where(field, f"vertices[{i}]"))
        check_lon_lat(p[0], p[1], _where(field, f"vertices[{i}]"))
    if len(set(pts)) != len(pts):
        raise LimitError("a polygon may not repeat a vertex", field)
    lons = [p[0] for p in pts]
    if max(lons) - min(lons) > 180.0:
        raise LimitError("polygons crossing the antimeridian are not supported", field)
    poly = Polygon(pts)
    if poly.convex_hull.area <= 0.0:
        raise LimitError("the polygon has no area (its vertices are collinear)", field)
    if not poly.is_valid:
        reason = explain_validity(poly)
        if "Self-intersection" in reason or "Ring Self-intersection" in reason:
            raise LimitError(f"the polygon intersects itself ({reason})", field)
        raise LimitError(f"invalid polygon ({reason})", field)
    if poly.area <= 0.0:
        raise LimitError("the polygon has no area", field)
    if max_area_km2 is not None:
        check_area(poly, max_area_km2, field)
    return poly


def geodesic_area_km2(poly: Polygon) -> float:
    """Area of a lon/lat polygon on the WGS84 ellipsoid, km^2."""
    area, _ = _GEOD.geometry_area_perimeter(poly)
    return abs(area) / 1e6


def check_area(poly: Polygon, max_area_km2: float, field: str | None = None) -> float:
    """The polygon's geodesic area (km^2), refused when above ``max_area_km2``."""
    area = geodesic_area_km2(poly)
    if area > max_area_km2:
        raise LimitError(
            f"the area is {area:.1f} km^2, more than the maximum of {max_area_km2:g} km^2", field
        )
    return area


def check_vertex_count(vertex_count: int, max_vertices: int, field: str | None = None) -> None:
    """Refuse a polygon with more than ``max_vertices`` vertices (``LIMITS_MAX_VERTICES``)."""
    if vertex_count > max_vertices:
        raise LimitError(f"a polygon may have at most {max_vertices} vertices, got {vertex_count}", field)


def check_time_window(
    time_start: float,
    time_end: float,
    now: float | None = None,
    horizon_days: float = F3548_PLAN_HORIZON_DAYS,
    field: str | None = None,
) -> None:
    """``time_end`` after ``time_start``, ``time_end`` not in the past, start within the plan horizon.

    Times are POSIX seconds; ``now`` defaults to the current time.
    """
    now = time.time() if now is None else now
    for name, t in (("time_start", time_start), ("time_end", time_end)):
        if not math.isfinite(t):
            raise LimitError("must be a finite time", _where(field, name))
    if not time_end > time_start:
        raise LimitError("time_end must be after time_start", _where(field, "time_end"))
    if time_end <= now:
        raise LimitError("time_end is in the past", _where(field, "time_end"))
    horizon = now + horizon_days * 86400.0
    if time_start > horizon:
        raise LimitError(
            f"time_start is more than {horizon_days:g} days ahead (the plan horizon)",
            _where(field, "time_start"),
        )


def check_altitudes(lower: float, upper: float, field: str | None = None) -> None:
    """Altitudes in metres W84, within F3548's range, ``lower`` strictly below ``upper``."""
    for name, v in (("altitude_lower", lower), ("altitude_upper", upper)):
        if not math.isfinite(v):
            raise LimitError("must be a finite altitude", _where(field, name))
        if not ALTITUDE_MIN_M <= v <= ALTITUDE_MAX_M:
            raise LimitError(
                f"{v} m is outside [{ALTITUDE_MIN_M:g}, {ALTITUDE_MAX_M:g}] m W84", _where(field, name)
            )
    if lower > upper:
        raise LimitError(
            f"altitude_lower ({lower} m) is above altitude_upper ({upper} m)", _where(field, "altitude_lower")
        )
    if lower == upper:
        raise LimitError("altitude_lower must be below altitude_upper (the band is empty)", field)


# -------------------------------------------------------------------- pydantic building blocks

Longitude = Annotated[float, Field(ge=-180.0, le=180.0, allow_inf_nan=False, description="degrees WGS84")]
Latitude = Annotated[float, Field(ge=-90.0, le=90.0, allow_inf_nan=False, description="degrees WGS84")]
AltitudeM = Annotated[
    float, Field(ge=ALTITUDE_MIN_M, le=ALTITUDE_MAX_M, allow_inf_nan=False, description="metres W84")
]


def _ring(value: list[list[float]]) -> list[list[float]]:
    check_polygon(value)
    return value


LonLatRing = Annotated[
    list[Annotated[list[float], Field(min_length=2, max_length=2)]],
    Field(min_length=3, max_length=F3548_MAX_VERTICES + 1, description="[lon, lat] vertices, degrees WGS84"),
    AfterValidator(_ring),
]
"""A polygon ring as [lon, lat] pairs (a closing vertex is optional), validated by :func:`check_polygon`."""


# -------------------------------------------------------------------- request body size (ASGI)


class BodySizeLimitMiddleware:
    """Refuse request bodies over ``max_bytes`` with 413 problem+json, before the app reads them.

    A declared ``Content-Length`` over the limit is refused at once; any other body is read up to the
    limit and then replayed to the app. Requests carrying a NUL character (raw or ``%00`` in the query
    string, raw or ``\\u0000`` in the body) are refused with 400: PostgreSQL cannot store it in text.
    """

    def __init__(self, app: Any, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = int(max_bytes)

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        query = scope.get("query_string", b"")
        if b"\x00" in query or b"%00" in query.lower() or "\x00" in scope.get("path", ""):
            await self._reply(send, 400, "Bad Request", "NUL characters are not accepted")
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    length = int(value)
                except ValueError:
                    await self._reply(send, 400, "Bad Request", "invalid Content-Length header")
                    return
                if length > self.max_bytes:
                    await self._too_large(send)
                    return
        chunks: list[bytes] = []
        total = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body = message.get("body", b"")
            total += len(body)
            if total > self.max_bytes:
                await self._too_large(send)
                return
            chunks.append(body)
            if not message.get("more_body", False):
                break
        data = b"".join(chunks)
        if b"\x00" in data or b"\\u0000" in data:
            await self._reply(send, 400, "Bad Request", "NUL characters are not accepted")
            return
        replayed = False

        async def replay() -> dict:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": data, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _too_large(self, send: Any) -> None:
        await self._reply(send, 413, "Content Too Large", f"the request body exceeds {self.max_bytes} bytes")

    @staticmethod
    async def _reply(send: Any, status: int, title: str, detail: str) -> None:
        body = json.dumps(problem_body(status, title, detail)).encode()
        await send(
            {
                "type": "http.response.start",
                "status": status,
                "headers": [
                    (b"content-type", PROBLEM.encode()),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})
