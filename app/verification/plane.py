"""The verification's own plane geometry: a Lambert azimuthal equal-area plane (pyproj, metres) and
the along-route progress measured in it; nothing shared with the planner's or the service's geometry."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import shapely
from pyproj import Transformer

from app.verification.model import VerificationError


class Plane:
    """A Lambert azimuthal equal-area plane (metres) centred at (lon0, lat0)."""

    def __init__(self, lon0: float, lat0: float) -> None:
        self._tr = Transformer.from_crs(
            "EPSG:4326", f"+proj=laea +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m", always_xy=True
        )

    def xy(self, lon: Any, lat: Any) -> tuple[np.ndarray, np.ndarray]:
        x, y = self._tr.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return np.asarray(x), np.asarray(y)

    def polygon(self, rings: Sequence[Sequence[Sequence[float]]]) -> shapely.Polygon:
        shells = [np.column_stack(self.xy(np.asarray(r)[:, 0], np.asarray(r)[:, 1])) for r in rings]
        return shapely.Polygon(shells[0], shells[1:])


def plane_for(airspace: Mapping[str, Any]) -> Plane:
    pts = []
    for f in airspace.get("features", []):
        g = f.get("geometry") or {}
        if g.get("type") == "Polygon":
            pts.extend(g["coordinates"][0])
        elif g.get("type") == "Point":
            pts.append(g["coordinates"])
    if not pts:
        raise VerificationError("the airspace has no geometry")
    a = np.asarray(pts, dtype=float)[:, :2]
    return Plane(float((a[:, 0].min() + a[:, 0].max()) / 2), float((a[:, 1].min() + a[:, 1].max()) / 2))


def progress_m(route_xy: np.ndarray, leg: int, x: float, y: float) -> float:
    """Along-route distance (m) of (x, y): its projection on leg ``leg`` or ``leg - 1``, the nearer.

    Legs are ``route_xy[j] -> route_xy[j + 1]``; the projection is clipped to the leg, except behind the
    origin and beyond the destination.
    """
    d = np.diff(route_xy, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(length)])
    best, out = math.inf, 0.0
    for j in (leg - 1, leg):
        if not 0 <= j < len(length) or length[j] <= 0:
            continue
        u = d[j] / length[j]
        a = float((x - route_xy[j, 0]) * u[0] + (y - route_xy[j, 1]) * u[1])
        a = max(a, 0.0) if j > 0 else a
        a = min(a, float(length[j])) if j < len(length) - 1 else a
        dist = math.hypot(x - (route_xy[j, 0] + a * u[0]), y - (route_xy[j, 1] + a * u[1]))
        if dist < best:
            best, out = dist, float(cum[j] + a)
    return out


def route_length_m(lonlat: np.ndarray) -> float:
    lat = np.radians(lonlat[:, 1])
    dx = np.diff(lonlat[:, 0]) * 111_320.0 * np.cos(lat[:-1])
    dy = np.diff(lonlat[:, 1]) * 111_320.0
    return float(np.hypot(dx, dy).sum())
