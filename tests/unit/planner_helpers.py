"""Shared helpers for the planner tests: scenario paths, small synthetic airspaces, independent checks."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from shapely.geometry import LineString, Point, Polygon, box, mapping

from app.domain.airspace import Airspace, parse_scenario
from app.domain.geo import LocalFrame

REPO = Path(__file__).resolve().parents[2]
DC_PATH = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
DEMO_PATH = REPO / "scenarios" / "demo-city.geojson"

FRAME = LocalFrame(10.0, 50.0)


def feature(kind: str, geom, **props) -> dict:
    """A scenario feature from a local-metres shapely geometry (converted to lon/lat)."""
    g = FRAME.geometry_to_wgs84(geom)
    return {"type": "Feature", "properties": {"kind": kind, **props}, "geometry": mapping(g)}


def scenario(
    bounds: Polygon, nfzs: list[tuple[str, Polygon, dict]], vertiports: dict[str, tuple[float, float]]
):
    feats = [feature("operational_bounds", bounds)]
    feats += [feature("nfz", poly, id=i, name=i, **extra) for i, poly, extra in nfzs]
    feats += [feature("vertiport", Point(xy), id=i, name=i) for i, xy in vertiports.items()]
    return {"type": "FeatureCollection", "name": "test", "features": feats}


def square_ring(cx: float, cy: float, outer: float, inner: float) -> Polygon:
    """A square ring (wall) centred at (cx, cy): half-sizes outer > inner, metres."""
    return Polygon(
        box(cx - outer, cy - outer, cx + outer, cy + outer).exterior.coords,
        [box(cx - inner, cy - inner, cx + inner, cy + inner).exterior.coords],
    )


def simple_airspace(nfzs=(), vertiports=None) -> Airspace:
    """A 4 x 4 km square airspace (frame-local metres around 0, 0) with given NFZs and vertiports."""
    vps = vertiports or {"W": (-1500.0, 0.0), "E": (1500.0, 0.0)}
    return parse_scenario(scenario(box(-2000, -2000, 2000, 2000), list(nfzs), vps))


def check_route(route, airspace: Airspace, clearance: float, max_turn_rad: float | None = None) -> None:
    """Independent checks with shapely: no NFZ crossed, inside the bounds, at least the clearance away."""
    wp = np.asarray(route.waypoints)
    line = LineString(wp)
    assert airspace.bounds.contains(line)
    assert airspace.bounds.exterior.distance(line) >= clearance - 1e-6
    for z in airspace.static_nfzs:
        assert not line.intersects(z.polygon), z.id
        assert z.polygon.distance(line) >= clearance - 1e-6, (z.id, z.polygon.distance(line))
    assert math.isclose(route.length_m, line.length, rel_tol=1e-9)
    assert np.all(np.diff(route.eta) > 0)
    assert np.all(route.eta_early <= route.eta + 1e-9) and np.all(route.eta <= route.eta_late + 1e-9)
    assert math.isclose(
        route.eta[-1] - route.departure, route.length_m / route.cruise_speed_mps, rel_tol=1e-9
    )
    if max_turn_rad is not None and len(wp) >= 3:
        d = np.diff(wp, axis=0)
        a = np.arctan2(d[:, 1], d[:, 0])
        turns = np.abs((np.diff(a) + np.pi) % (2 * np.pi) - np.pi)
        assert turns.max() <= max_turn_rad + 1e-6
