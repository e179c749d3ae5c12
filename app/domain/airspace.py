"""The airspace: operational bounds, no-fly zones and vertiports, and its scenario GeoJSON format.

A scenario is a GeoJSON FeatureCollection whose features carry ``properties.kind``:

* ``operational_bounds``: one Polygon, the area every route must stay inside;
* ``nfz``: a Polygon no-fly zone with ``id`` and ``name``; optionally ``altitude_lower_m`` /
  ``altitude_upper_m`` (metres) and ``time_start`` / ``time_end`` (RFC 3339) for a temporary restriction;
* ``vertiport``: a Point with ``id`` and ``name``; optionally ``pads`` (an integer >= 1, default 1: how
  many take-offs and landings it handles at once), ``movement_s`` (seconds one take-off or landing
  holds a pad; absent: the service's default, see :mod:`app.domain.pads`), ``pad_spacing_m`` (metres,
  default 0: every pad at the point; > 0: the pads on a grid of that spacing centred on it, each of
  whose places must keep the clearance from the bounds and the NFZs) and ``pad_columns`` (pads a row
  of that grid, east-west; default: a square).

Coordinates are WGS84 lon/lat. Parsing validates everything at once and raises :class:`ScenarioError`
listing every problem.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import shapely
from shapely.geometry import Point, Polygon, mapping, shape
from shapely.validation import explain_validity

from app.domain.geo import LocalFrame, frame_for
from app.domain.pads import pad_layout

DEFAULT_CLEARANCE_M = 50.0


class ScenarioError(ValueError):
    """A scenario failed validation; ``problems`` lists every problem found."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


@dataclass(frozen=True)
class Vertiport:
    """A departure/arrival point. ``xy`` is in the airspace's local frame (metres). ``pads``: pads (FATOs);
    ``movement_s``: seconds one take-off or landing holds a pad (None: the service's default)."""

    id: str
    name: str
    lon: float
    lat: float
    xy: tuple[float, float]
    pads: int = 1
    movement_s: float | None = None
    pad_spacing_m: float = 0.0
    pad_columns: int | None = None

    @property
    def pad_positions(self) -> tuple[tuple[float, float], ...]:
        """The places of pads 1..pads (local metres, :func:`~app.domain.pads.pad_layout`)."""
        return pad_layout(self.xy, self.pads, self.pad_spacing_m, self.pad_columns)


@dataclass(frozen=True)
class NoFlyZone:
    """A no-fly zone. ``polygon`` is in local metres; altitudes in metres; times in POSIX seconds.

    A zone with no time window is static (always active); with no altitude band it covers all altitudes.
    """

    id: str
    name: str
    polygon: Polygon
    polygon_wgs84: Polygon
    altitude_lower_m: float | None = None
    altitude_upper_m: float | None = None
    time_start: float | None = None
    time_end: float | None = None

    @property
    def is_static(self) -> bool:
        return self.time_start is None and self.time_end is None

    def active_during(self, t0: float, t1: float) -> bool:
        """True when the zone is active at any time in [t0, t1] (POSIX seconds)."""
        start = float("-inf") if self.time_start is None else self.time_start
        end = float("inf") if self.time_end is None else self.time_end
        return start <= t1 and t0 <= end


@dataclass(frozen=True)
class Airspace:
    """Bounds, NFZs and vertiports; geometry in the local frame ``frame`` (metres)."""

    name: str
    frame: LocalFrame
    bounds: Polygon
    bounds_wgs84: Polygon
    nfzs: tuple[NoFlyZone, ...]
    vertiports: Mapping[str, Vertiport]
    description: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def static_nfzs(self) -> tuple[NoFlyZone, ...]:
        return tuple(z for z in self.nfzs if z.is_static)

    def vertiport(self, vertiport_id: str | int) -> Vertiport:
        """The vertiport with this id; raises KeyError with a clear message."""
        key = str(vertiport_id)
        try:
            return self.vertiports[key]
        except KeyError:
            known = ", ".join(sorted(self.vertiports))
            raise KeyError(f"unknown vertiport {key!r} (known: {known})") from None

    def with_nfzs(self, extra: Iterable[NoFlyZone]) -> Airspace:
        """A copy with more no-fly zones (e.g. temporary constraints)."""
        return replace(self, nfzs=self.nfzs + tuple(extra))

    def to_geojson(self) -> dict[str, Any]:
        """The scenario GeoJSON (WGS84) this airspace was parsed from, modulo formatting."""
        features: list[dict[str, Any]] = [
            {
                "type": "Feature",
                "properties": {"kind": "operational_bounds", "name": "Operational bounds"},
                "geometry": mapping(self.bounds_wgs84),
            }
        ]
        for z in self.nfzs:
            props: dict[str, Any] = {"kind": "nfz", "id": z.id, "name": z.name}
            if z.altitude_lower_m is not None:
                props["altitude_lower_m"] = z.altitude_lower_m
            if z.altitude_upper_m is not None:
                props["altitude_upper_m"] = z.altitude_upper_m
            if z.time_start is not None:
                props["time_start"] = format_time(z.time_start)
            if z.time_end is not None:
                props["time_end"] = format_time(z.time_end)
            features.append({"type": "Feature", "properties": props, "geometry": mapping(z.polygon_wgs84)})
        for v in self.vertiports.values():
            vprops: dict[str, Any] = {"kind": "vertiport", "id": v.id, "name": v.name}
            if v.pads != 1:
                vprops["pads"] = v.pads
            if v.movement_s is not None:
                vprops["movement_s"] = v.movement_s
            if v.pad_spacing_m > 0:
                vprops["pad_spacing_m"] = v.pad_spacing_m
            if v.pad_columns is not None:
                vprops["pad_columns"] = v.pad_columns
            features.append(
                {
                    "type": "Feature",
                    "properties": vprops,
                    "geometry": {"type": "Point", "coordinates": [v.lon, v.lat]},
                }
            )
        return {
            "type": "FeatureCollection",
            "name": self.name,
            "description": self.description,
            "features": features,
        }


def parse_time(value: Any) -> float:
    """RFC 3339 / ISO 8601 time -> POSIX seconds. A time without zone is rejected."""
    if isinstance(value, datetime):
        dt = value
    elif isinstance(value, str):
        dt = datetime.fromisoformat(value.replace("Z", "+00:00"))
    else:
        raise ValueError(f"not a time: {value!r}")
    if dt.tzinfo is None:
        raise ValueError(f"time {value!r} has no time zone (use e.g. 'Z')")
    return dt.timestamp()


def format_time(t: float) -> str:
    """POSIX seconds -> RFC 3339 in UTC with a 'Z' suffix, millisecond precision."""
    return datetime.fromtimestamp(t, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _polygon(feature_name: str, geom: Any, problems: list[str]) -> Polygon | None:
    try:
        poly = shape(geom)
    except Exception as exc:  # shapely raises several types for malformed GeoJSON
        problems.append(f"{feature_name}: malformed geometry ({exc})")
        return None
    if not isinstance(poly, Polygon):
        problems.append(f"{feature_name}: expected a Polygon, got {poly.geom_type}")
        return None
    if len(poly.exterior.coords) < 4:
        problems.append(f"{feature_name}: a polygon needs at least 3 distinct vertices")
        return None
    if not poly.is_valid:
        problems.append(f"{feature_name}: invalid polygon ({explain_validity(poly)})")
        return None
    if poly.area == 0:
        problems.append(f"{feature_name}: polygon has zero area")
        return None
    minx, miny, maxx, maxy = poly.bounds
    if minx < -180 or maxx > 180 or miny < -90 or maxy > 90:
        problems.append(f"{feature_name}: coordinates out of lon/lat range")
        return None
    return poly


_NOT_A_NUMBER = "{where}: {key} must be a number, got {value!r}"
MAX_PADS = 1000
MAX_MOVEMENT_S = 3600.0
MAX_PAD_SPACING_M = 1000.0


def _pad_props(
    props: Mapping[str, Any], where: str, problems: list[str]
) -> tuple[int, float | None, float, int | None]:
    """A vertiport's ``pads`` (default 1), ``movement_s`` (default None), ``pad_spacing_m`` (default
    0) and ``pad_columns`` (default None); problems name the feature."""
    columns = props.get("pad_columns")
    if columns is not None and (isinstance(columns, bool) or not isinstance(columns, int) or columns < 1):
        problems.append(f"{where}: pad_columns must be an integer >= 1, got {columns!r}")
        columns = None
    pads, movement = props.get("pads", 1), props.get("movement_s")
    spacing = props.get("pad_spacing_m", 0.0)
    if spacing is None:
        spacing = 0.0
    if (
        isinstance(spacing, bool)
        or not isinstance(spacing, int | float)
        or not 0 <= float(spacing) <= MAX_PAD_SPACING_M
    ):
        problems.append(
            f"{where}: pad_spacing_m must be a number of metres in [0, {MAX_PAD_SPACING_M:g}], "
            f"got {spacing!r}"
        )
        spacing = 0.0
    if pads is None:
        pads = 1
    if isinstance(pads, bool) or not isinstance(pads, int) or not 1 <= pads <= MAX_PADS:
        problems.append(f"{where}: pads must be an integer from 1 to {MAX_PADS}, got {pads!r}")
        pads = 1
    if movement is not None:
        ok = isinstance(movement, int | float) and not isinstance(movement, bool)
        if not ok or not 0 < float(movement) <= MAX_MOVEMENT_S:
            problems.append(
                f"{where}: movement_s must be a number of seconds in (0, {MAX_MOVEMENT_S:g}], "
                f"got {movement!r}"
            )
            movement = None
        else:
            movement = float(movement)
    return int(pads), movement, float(spacing), columns


_NOT_A_TIME = "{where}: {key}: {exc}"


def _optional(
    props: Mapping[str, Any],
    key: str,
    where: str,
    problems: list[str],
    parse: Callable[[Any], float],
    problem: str,
) -> float | None:
    """``parse(props[key])``, None when the property is absent. When ``parse`` fails (TypeError or
    ValueError), ``problem`` formatted with ``where``, ``key``, ``value`` and ``exc`` is added to
    ``problems`` and the result is None."""
    if props.get(key) is None:
        return None
    try:
        return parse(props[key])
    except (TypeError, ValueError) as exc:
        problems.append(problem.format(where=where, key=key, value=props[key], exc=exc))
        return None


def parse_scenario(doc: Mapping[str, Any], clearance_m: float = DEFAULT_CLEARANCE_M) -> Airspace:
    """Parse and validate a scenario GeoJSON document.

    Checks: a single valid operational bounds polygon; valid polygons for every NFZ; unique ids;
    consistent altitude and time bands; every vertiport inside the bounds, outside every static NFZ
    and at least ``clearance_m`` metres from it and from the bounds. All problems are reported together.
    """
    problems: list[str] = []
    if not isinstance(doc, Mapping) or doc.get("type") != "FeatureCollection":
        raise ScenarioError(["scenario must be a GeoJSON FeatureCollection"])
    features = doc.get("features")
    if not isinstance(features, list):
        raise ScenarioError(["scenario has no 'features' list"])

    bounds_wgs: list[Polygon] = []
    raw_nfz: list[tuple[str, str, Polygon, Mapping[str, Any]]] = []
    raw_vp: list[tuple[str, str, float, float, int, float | None, float, int | None]] = []
    seen_ids: dict[str, str] = {}

    for i, feat in enumerate(features):
        where = f"feature {i}"
        if not isinstance(feat, Mapping) or not isinstance(feat.get("properties"), Mapping):
            problems.append(f"{where}: not a GeoJSON Feature with properties")
            continue
        props = feat["properties"]
        kind = props.get("kind")
        fid = props.get("id")
        name = str(props.get("name") or (fid if fid is not None else ""))
        if kind in ("nfz", "vertiport"):
            if fid is None or str(fid) == "":
                problems.append(f"{where} ({kind}): missing id")
                continue
            fid = str(fid)
            where = f"{kind} {fid!r}"
            if fid in seen_ids:
                problems.append(f"{where}: duplicate id (also used by a {seen_ids[fid]})")
                continue
            seen_ids[fid] = kind
        geom = feat.get("geometry")
        if kind == "operational_bounds":
            poly = _polygon("operational bounds", geom, problems)
            if poly is not None:
                bounds_wgs.append(poly)
        elif kind == "nfz":
            poly = _polygon(where, geom, problems)
            if poly is not None:
                raw_nfz.append((fid, name, poly, props))
        elif kind == "vertiport":
            coords = geom.get("coordinates") if isinstance(geom, Mapping) else None
            if (
                not isinstance(geom, Mapping)
                or geom.get("type") != "Point"
                or not isinstance(coords, list | tuple)
                or len(coords) < 2
            ):
                problems.append(f"{where}: expected a Point geometry")
                continue
            try:
                lon, lat = float(coords[0]), float(coords[1])
            except (TypeError, ValueError):
                problems.append(f"{where}: coordinates must be numbers")
                continue
            if not (-180 <= lon <= 180 and -90 <= lat <= 90):
                problems.append(f"{where}: coordinates out of lon/lat range")
                continue
            raw_vp.append((fid, name, lon, lat, *_pad_props(props, where, problems)))
        else:
            problems.append(f"{where}: unknown kind {kind!r} (operational_bounds, nfz or vertiport)")

    if len(bounds_wgs) != 1:
        problems.append(f"scenario needs exactly one operational_bounds polygon, found {len(bounds_wgs)}")
        raise ScenarioError(problems)

    frame = frame_for(bounds_wgs[0])
    bounds = frame.geometry_to_local(bounds_wgs[0])
    nfzs: list[NoFlyZone] = []
    for fid, name, poly, props in raw_nfz:
        where = f"nfz {fid!r}"
        lo = _optional(props, "altitude_lower_m", where, problems, float, _NOT_A_NUMBER)
        hi = _optional(props, "altitude_upper_m", where, problems, float, _NOT_A_NUMBER)
        t0 = _optional(props, "time_start", where, problems, parse_time, _NOT_A_TIME)
        t1 = _optional(props, "time_end", where, problems, parse_time, _NOT_A_TIME)
        if lo is not None and hi is not None and lo >= hi:
            problems.append(f"{where}: altitude_lower_m ({lo}) must be below altitude_upper_m ({hi})")
        if t0 is not None and t1 is not None and t1 <= t0:
            problems.append(f"{where}: time_end must be after time_start")
        local = frame.geometry_to_local(poly)
        if not local.intersects(bounds):
            problems.append(f"{where}: lies entirely outside the operational bounds")
        nfzs.append(NoFlyZone(fid, name, local, poly, lo, hi, t0, t1))

    vertiports: dict[str, Vertiport] = {}
    static = [z for z in nfzs if z.is_static]
    static_tree = shapely.STRtree([z.polygon for z in static]) if static else None
    for fid, name, lon, lat, pads, movement, spacing, columns in raw_vp:
        x, y = frame.point_to_local(lon, lat)
        vertiport = Vertiport(fid, name, lon, lat, (x, y), pads, movement, spacing, columns)
        places = [(f"vertiport {fid!r}", (x, y))]  # its point, and its pads' places when they are spread
        if spacing > 0:
            places += [(f"vertiport {fid!r} pad {k + 1}", p) for k, p in enumerate(vertiport.pad_positions)]
        for where, place in places:
            problems.extend(_place_problems(Point(place), where, bounds, static, static_tree, clearance_m))
        vertiports[fid] = vertiport

    if problems:
        raise ScenarioError(problems)
    return Airspace(
        name=str(doc.get("name") or "airspace"),
        frame=frame,
        bounds=bounds,
        bounds_wgs84=bounds_wgs[0],
        nfzs=tuple(nfzs),
        vertiports=vertiports,
        description=str(doc.get("description") or ""),
    )


def _place_problems(
    pt: Point,
    where: str,
    bounds: Polygon,
    static: list[NoFlyZone],
    static_tree: shapely.STRtree | None,
    clearance_m: float,
) -> list[str]:
    """Why a vertiport's (or pad's) place may not be used: outside the bounds, or closer than the
    clearance to them or to a static NFZ."""
    problems = []
    if not bounds.contains(pt):
        problems.append(f"{where}: outside the operational bounds")
    elif bounds.exterior.distance(pt) < clearance_m:
        problems.append(
            f"{where}: {bounds.exterior.distance(pt):.1f} m from the bounds, closer than the "
            f"clearance {clearance_m:g} m"
        )
    if static_tree is not None:
        for idx in static_tree.query(pt, predicate="dwithin", distance=clearance_m):
            zone = static[int(idx)]
            d = zone.polygon.distance(pt)
            if d == 0:
                problems.append(f"{where}: inside no-fly zone {zone.id!r}")
            else:
                problems.append(
                    f"{where}: {d:.1f} m from no-fly zone {zone.id!r}, closer than the clearance "
                    f"{clearance_m:g} m"
                )
    return problems


def load_scenario(path: str | Path, clearance_m: float = DEFAULT_CLEARANCE_M) -> Airspace:
    """Read and validate a scenario file. Raises ScenarioError (also for unreadable / non-JSON files)."""
    try:
        doc = json.loads(Path(path).read_text())
    except OSError as exc:
        raise ScenarioError([f"cannot read {path}: {exc.strerror or exc}"]) from exc
    except json.JSONDecodeError as exc:
        raise ScenarioError([f"{path} is not valid JSON: {exc}"]) from exc
    return parse_scenario(doc, clearance_m)
