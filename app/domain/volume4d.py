"""Volume4D: the published, framework-free form of an operational volume (ASTM F3548-21 shape).

A :class:`Volume4D` is an extruded polygon in space-time:

* ``outline``: the footprint as WGS84 (lon, lat) vertices in degrees, an open ring (the first vertex is
  not repeated at the end, as F3548 requires);
* ``altitude_lower`` / ``altitude_upper``: metres above the WGS84 ellipsoid (F3548 reference "W84");
* ``time_start`` / ``time_end``: POSIX seconds (UTC).

An unbounded side (allowed in an F3548 *area of interest*, never in a published intent volume) is
``-inf`` / ``+inf``. :meth:`Volume4D.to_f3548` and :meth:`Volume4D.from_f3548` map to and from plain
dicts whose field names and shapes are exactly those of the F3548-21 OpenAPI ``Volume4D`` (``volume``
with ``outline_polygon.vertices[{lng, lat}]`` or ``outline_circle``, ``altitude_lower/upper`` as
``{value, reference: "W84", units: "M"}``, ``time_start/end`` as ``{value: RFC 3339 in Z, format:
"RFC3339"}``). This module imports no wire-format library: the mapping is written out here.

Intersection is layered: time first, then altitude, then the footprints in a local metric plane.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import lru_cache
from typing import Any

import numpy as np
from pyproj import Geod
from shapely.geometry import Polygon

from app.domain.geo import LocalFrame
from app.domain.volumes import OperationalVolume, intersects_4d, overlaps

ALTITUDE_REFERENCE = "W84"
ALTITUDE_UNITS = "M"
TIME_FORMAT = "RFC3339"
# Vertices used to approximate an F3548 outline_circle (the polygon circumscribes the circle).
CIRCLE_VERTICES = 32

PREFILTER_MARGIN_DEG = 1e-5  # ~1 m: lon/lat prefilters (e.g. PostGIS) grown by this only over-select

_GEOD = Geod(ellps="WGS84")


class Volume4DError(ValueError):
    """A Volume4D (or its F3548 dict) is malformed; the message names the offending field."""


@dataclass(frozen=True)
class Volume4D:
    """Extruded WGS84 polygon with an altitude band (m, W84) and a time range (POSIX s)."""

    outline: tuple[tuple[float, float], ...]
    altitude_lower: float = -math.inf
    altitude_upper: float = math.inf
    time_start: float = -math.inf
    time_end: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, "outline", tuple((float(p[0]), float(p[1])) for p in self.outline))
        for name in ("altitude_lower", "altitude_upper", "time_start", "time_end"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if len(self.outline) < 3:
            raise Volume4DError(f"outline needs at least 3 vertices, got {len(self.outline)}")
        for i, (lon, lat) in enumerate(self.outline):
            if not (math.isfinite(lon) and math.isfinite(lat)):
                raise Volume4DError(f"outline vertex {i} is not finite: ({lon}, {lat})")
            if not (-180.0 <= lon <= 180.0 and -90.0 <= lat <= 90.0):
                raise Volume4DError(f"outline vertex {i} out of range: lon {lon}, lat {lat}")
        for name in ("altitude_lower", "altitude_upper", "time_start", "time_end"):
            if math.isnan(getattr(self, name)):
                raise Volume4DError(f"{name} is NaN")
        if self.altitude_lower > self.altitude_upper:
            raise Volume4DError(
                f"altitude_lower {self.altitude_lower} m is above altitude_upper {self.altitude_upper} m"
            )
        if self.time_start > self.time_end:
            raise Volume4DError("time_start is after time_end")

    # ---------------------------------------------------------------- geometry

    def polygon_wgs84(self) -> Polygon:
        """The footprint as a shapely Polygon in lon/lat degrees."""
        return Polygon(self.outline)

    def footprint_local(self, frame: LocalFrame) -> Polygon:
        """The footprint in ``frame``'s local metres."""
        arr = np.asarray(self.outline, dtype=float)
        x, y = frame.to_local(arr[:, 0], arr[:, 1])
        return Polygon(np.column_stack([x, y]))

    def bounds(self) -> tuple[float, float, float, float]:
        """(min lon, min lat, max lon, max lat) in degrees."""
        arr = np.asarray(self.outline, dtype=float)
        return (
            float(arr[:, 0].min()),
            float(arr[:, 1].min()),
            float(arr[:, 0].max()),
            float(arr[:, 1].max()),
        )

    # ---------------------------------------------------------------- 4D intersection

    def overlaps_time(self, other: Volume4D) -> bool:
        """Open-interval overlap: volumes that only touch at an instant do not overlap."""
        return overlaps(self.time_start, self.time_end, other.time_start, other.time_end)

    def overlaps_altitude(self, other: Volume4D) -> bool:
        """Open-interval overlap of the altitude bands (metres W84)."""
        return overlaps(self.altitude_lower, self.altitude_upper, other.altitude_lower, other.altitude_upper)

    def intersects(self, other: Volume4D, frame: LocalFrame | None = None) -> bool:
        """4D intersection (:func:`app.domain.volumes.intersects_4d`) with the footprints in a local plane.

        Footprints are compared in ``frame`` (local metres) or, when none is given, in a local frame
        centred on the two volumes' joint bounding box. Touching footprints intersect.
        """
        return intersects_4d(
            (self.time_start, self.time_end),
            (other.time_start, other.time_end),
            (self.altitude_lower, self.altitude_upper),
            (other.altitude_lower, other.altitude_upper),
            lambda: self._local_pair(other, frame),
        )

    def _local_pair(self, other: Volume4D, frame: LocalFrame | None) -> tuple[Polygon, Polygon] | None:
        """Both footprints in ``frame`` (or one near both); None when their lon/lat boxes are disjoint."""
        a, b = self.bounds(), other.bounds()
        if a[0] > b[2] or b[0] > a[2] or a[1] > b[3] or b[1] > a[3]:
            return None
        if frame is None:
            frame = _frame_near(
                (min(a[0], b[0]) + max(a[2], b[2])) / 2, (min(a[1], b[1]) + max(a[3], b[3])) / 2
            )
        return self.footprint_local(frame), other.footprint_local(frame)

    # ---------------------------------------------------------------- F3548 mapping

    def to_f3548(self) -> dict[str, Any]:
        """The F3548-21 ``Volume4D`` dict. Times are rounded outward to the millisecond."""
        volume: dict[str, Any] = {
            "outline_polygon": {
                "vertices": [{"lng": float(lon), "lat": float(lat)} for lon, lat in self.outline]
            }
        }
        if math.isfinite(self.altitude_lower):
            volume["altitude_lower"] = _altitude(self.altitude_lower)
        if math.isfinite(self.altitude_upper):
            volume["altitude_upper"] = _altitude(self.altitude_upper)
        out: dict[str, Any] = {"volume": volume}
        if math.isfinite(self.time_start):
            out["time_start"] = f3548_time(self.time_start, round_up=False)
        if math.isfinite(self.time_end):
            out["time_end"] = f3548_time(self.time_end, round_up=True)
        return out

    @classmethod
    def from_f3548(cls, d: object) -> Volume4D:
        """Parse an F3548-21 ``Volume4D`` dict (any JSON value is checked); raises
        :class:`Volume4DError` naming the bad field."""
        if not isinstance(d, Mapping):
            raise Volume4DError("Volume4D must be an object")
        vol = d.get("volume")
        if not isinstance(vol, Mapping):
            raise Volume4DError("volume: required object is missing")
        polygon, circle = vol.get("outline_polygon"), vol.get("outline_circle")
        if (polygon is None) == (circle is None):
            raise Volume4DError("volume: exactly one of outline_polygon and outline_circle is required")
        outline = _parse_polygon(polygon) if polygon is not None else _parse_circle(circle)
        return cls(
            outline=outline,
            altitude_lower=_parse_altitude(vol.get("altitude_lower"), "volume.altitude_lower", -math.inf),
            altitude_upper=_parse_altitude(vol.get("altitude_upper"), "volume.altitude_upper", math.inf),
            time_start=_parse_time_field(d.get("time_start"), "time_start", -math.inf),
            time_end=_parse_time_field(d.get("time_end"), "time_end", math.inf),
        )

    @property
    def is_bounded(self) -> bool:
        """True when altitudes and times are all finite (required for a published intent volume)."""
        return all(
            math.isfinite(v)
            for v in (self.altitude_lower, self.altitude_upper, self.time_start, self.time_end)
        )


def from_operational_volume(ov: OperationalVolume, frame: LocalFrame) -> Volume4D:
    """An OV's published form: its footprint (local metres in ``frame``) converted to WGS84 lon/lat.

    The closing vertex and consecutive duplicate vertices are dropped (F3548 forbids both).
    """
    ring = np.asarray(ov.footprint.exterior.coords, dtype=float)
    lon, lat = frame.to_wgs84(ring[:, 0], ring[:, 1])
    outline = _open_ring(zip(np.atleast_1d(lon).tolist(), np.atleast_1d(lat).tolist(), strict=True))
    return Volume4D(
        outline=outline,
        altitude_lower=float(ov.altitude_lower_m),
        altitude_upper=float(ov.altitude_upper_m),
        time_start=float(ov.time_start),
        time_end=float(ov.time_end),
    )


def from_polygon_wgs84(
    polygon: Polygon, altitude_lower: float, altitude_upper: float, time_start: float, time_end: float
) -> Volume4D:
    """A Volume4D from a lon/lat (degrees) shapely polygon's exterior ring."""
    return Volume4D(
        outline=_open_ring((float(x), float(y)) for x, y, *_ in polygon.exterior.coords),
        altitude_lower=altitude_lower,
        altitude_upper=altitude_upper,
        time_start=time_start,
        time_end=time_end,
    )


from_f3548 = Volume4D.from_f3548


# -------------------------------------------------------------------- time helpers


def f3548_time(t: float, round_up: bool = False) -> dict[str, str]:
    """POSIX seconds -> F3548 ``Time`` ({value: RFC 3339 UTC with 'Z', format: "RFC3339"}).

    Rounded to the millisecond, down by default and up with ``round_up`` (so a volume's published
    time range never shrinks).
    """
    ms = math.ceil(t * 1000.0 - 1e-6) if round_up else math.floor(t * 1000.0 + 1e-6)
    dt = datetime.fromtimestamp(ms // 1000, UTC).replace(microsecond=(ms % 1000) * 1000)
    return {"value": dt.isoformat(timespec="milliseconds").replace("+00:00", "Z"), "format": TIME_FORMAT}


def parse_rfc3339(value: Any, where: str = "time") -> float:
    """RFC 3339 string (with 'Z' or an offset) -> POSIX seconds; a time without zone is refused."""
    if not isinstance(value, str):
        raise Volume4DError(f"{where}: expected an RFC 3339 string, got {type(value).__name__}")
    text = value.strip()
    if text[-1:] in ("Z", "z"):
        text = text[:-1] + "+00:00"
    try:
        dt = datetime.fromisoformat(text)
    except ValueError:
        raise Volume4DError(f"{where}: {value!r} is not an RFC 3339 time") from None
    if dt.tzinfo is None:
        raise Volume4DError(f"{where}: {value!r} has no time zone (use 'Z')")
    return dt.timestamp()


# -------------------------------------------------------------------- private parsing helpers


def _altitude(value: float) -> dict[str, Any]:
    return {"value": float(value), "reference": ALTITUDE_REFERENCE, "units": ALTITUDE_UNITS}


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise Volume4DError(f"{where}: expected a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise Volume4DError(f"{where}: not a finite number")
    return out


_ALTITUDE_FIXED = {"reference": ALTITUDE_REFERENCE, "units": ALTITUDE_UNITS}
_TIME_FIXED = {"format": TIME_FORMAT}


def _value_object(
    obj: Any,
    where: str,
    default: float,
    fixed: Mapping[str, str],
    parse: Callable[[Any, str], float],
    fields: str = "",
) -> float:
    """The parsed ``value`` of an F3548 ``{value, ...}`` object, ``default`` when ``obj`` is None. Each
    ``fixed`` field (e.g. ``units``) may be left out, else it must be the one value we support."""
    if obj is None:
        return default
    if not isinstance(obj, Mapping):
        raise Volume4DError(f"{where}: expected an object{fields}")
    for key, supported in fixed.items():
        got = obj.get(key, supported)
        if got != supported:
            raise Volume4DError(f"{where}.{key}: only {supported!r} is supported, got {got!r}")
    return parse(obj.get("value"), f"{where}.value")


def _parse_altitude(alt: Any, where: str, default: float) -> float:
    """An F3548 ``Altitude`` (metres W84)."""
    return _value_object(alt, where, default, _ALTITUDE_FIXED, _number)


def _parse_time_field(t: Any, where: str, default: float) -> float:
    """An F3548 ``Time`` (RFC 3339) -> POSIX seconds."""
    return _value_object(t, where, default, _TIME_FIXED, parse_rfc3339, " {value, format}")


def _parse_polygon(polygon: Any) -> tuple[tuple[float, float], ...]:
    if not isinstance(polygon, Mapping) or not isinstance(polygon.get("vertices"), list):
        raise Volume4DError("volume.outline_polygon.vertices: required list is missing")
    pts = []
    for i, v in enumerate(polygon["vertices"]):
        where = f"volume.outline_polygon.vertices[{i}]"
        if not isinstance(v, Mapping):
            raise Volume4DError(f"{where}: expected an object {{lng, lat}}")
        pts.append((_number(v.get("lng"), f"{where}.lng"), _number(v.get("lat"), f"{where}.lat")))
    return _open_ring(pts)


def _parse_circle(circle: Any) -> tuple[tuple[float, float], ...]:
    if not isinstance(circle, Mapping):
        raise Volume4DError("volume.outline_circle: expected an object")
    center, radius = circle.get("center"), circle.get("radius")
    if not isinstance(center, Mapping) or not isinstance(radius, Mapping):
        raise Volume4DError("volume.outline_circle: center and radius are required")
    lon = _number(center.get("lng"), "volume.outline_circle.center.lng")
    lat = _number(center.get("lat"), "volume.outline_circle.center.lat")
    if radius.get("units", "M") != "M":
        raise Volume4DError("volume.outline_circle.radius.units: only 'M' is supported")
    r = _number(radius.get("value"), "volume.outline_circle.radius.value")
    if r <= 0:
        raise Volume4DError("volume.outline_circle.radius.value: must be positive")
    return circle_outline(lon, lat, r)


def circle_outline(
    lon: float, lat: float, radius_m: float, n: int = CIRCLE_VERTICES
) -> tuple[tuple[float, float], ...]:
    """An n-gon (lon/lat degrees) that contains the geodesic circle of ``radius_m`` metres."""
    az = np.linspace(0.0, 360.0, n, endpoint=False)
    r_out = radius_m / math.cos(math.pi / n)  # vertices pushed out so the edges clear the circle
    lons, lats, _ = _GEOD.fwd(np.full(n, lon), np.full(n, lat), az, np.full(n, r_out))
    return tuple((float(a), float(b)) for a, b in zip(lons, lats, strict=True))


def _open_ring(points: Iterable[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """Drop consecutive duplicate vertices and a closing vertex equal to the first."""
    out: list[tuple[float, float]] = []
    for p in points:
        q = (float(p[0]), float(p[1]))
        if not out or q != out[-1]:
            out.append(q)
    if len(out) > 1 and out[0] == out[-1]:
        out.pop()
    return tuple(out)


@lru_cache(maxsize=256)
def _frame_at(lon_key: float, lat_key: float) -> LocalFrame:
    return LocalFrame(lon_key, lat_key)


def _frame_near(lon: float, lat: float) -> LocalFrame:
    """A local frame centred within ~1 km of (lon, lat), cached (building a projection costs ~1 ms)."""
    return _frame_at(round(lon, 2), round(lat, 2))
