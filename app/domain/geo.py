"""Coordinate frames and small geometry helpers.

The planner and the volume fitting work in a *local metric frame*: an azimuthal equidistant projection
centred on the airspace, x east and y north, in metres. Everything outside the domain speaks WGS84
lon/lat (degrees). :class:`LocalFrame` converts between the two.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import shapely
from pyproj import CRS, Transformer
from shapely.geometry import LineString, Polygon
from shapely.geometry.base import BaseGeometry

ArrayLike = float | Sequence[float] | np.ndarray


class LocalFrame:
    """WGS84 lon/lat (degrees) <-> local east/north metres around an origin (lon0, lat0).

    Uses an azimuthal equidistant projection on the WGS84 ellipsoid, so distances from the origin are
    exact and distortion stays below 1e-5 over a city-sized area (tens of km).
    """

    def __init__(self, lon0: float, lat0: float) -> None:
        self.lon0 = float(lon0)
        self.lat0 = float(lat0)
        crs = CRS.from_proj4(f"+proj=aeqd +lat_0={self.lat0} +lon_0={self.lon0} +datum=WGS84 +units=m")
        self._fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        self._inv = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)

    def __repr__(self) -> str:
        return f"LocalFrame(lon0={self.lon0!r}, lat0={self.lat0!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, LocalFrame) and (self.lon0, self.lat0) == (other.lon0, other.lat0)

    def __hash__(self) -> int:
        return hash((self.lon0, self.lat0))

    def to_local(self, lon: ArrayLike, lat: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 lon/lat in degrees -> (x, y) in metres."""
        x, y = self._fwd.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return np.asarray(x), np.asarray(y)

    def to_wgs84(self, x: ArrayLike, y: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Local (x, y) in metres -> WGS84 lon/lat in degrees."""
        lon, lat = self._inv.transform(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return np.asarray(lon), np.asarray(lat)

    def point_to_local(self, lon: float, lat: float) -> tuple[float, float]:
        x, y = self._fwd.transform(float(lon), float(lat))
        return float(x), float(y)

    def point_to_wgs84(self, x: float, y: float) -> tuple[float, float]:
        lon, lat = self._inv.transform(float(x), float(y))
        return float(lon), float(lat)

    def geometry_to_local(self, geom: BaseGeometry) -> BaseGeometry:
        """Any shapely geometry from lon/lat degrees to local metres."""
        return shapely.transform(geom, lambda c: np.column_stack(self.to_local(c[:, 0], c[:, 1])))

    def geometries_to_local(self, geoms: Sequence[BaseGeometry]) -> list[BaseGeometry]:
        """Many shapely geometries from lon/lat degrees to local metres, in one vectorised transform."""
        if not geoms:
            return []
        arr = np.empty(len(geoms), dtype=object)
        arr[:] = list(geoms)
        out = shapely.transform(arr, lambda c: np.column_stack(self.to_local(c[:, 0], c[:, 1])))
        return list(out)

    def geometry_to_wgs84(self, geom: BaseGeometry) -> BaseGeometry:
        """Any shapely geometry from local metres to lon/lat degrees."""
        return shapely.transform(geom, lambda c: np.column_stack(self.to_wgs84(c[:, 0], c[:, 1])))

    def coords_to_wgs84(self, xy: np.ndarray | Iterable[Sequence[float]]) -> list[list[float]]:
        """An (n, 2) array of local metres -> a list of [lon, lat] pairs (degrees)."""
        arr = np.asarray(xy, dtype=float).reshape(-1, 2)
        lon, lat = self.to_wgs84(arr[:, 0], arr[:, 1])
        return [[float(a), float(b)] for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat), strict=True)]


def frame_for(geom_wgs84: BaseGeometry) -> LocalFrame:
    """A local frame centred on the bounding-box centre of a lon/lat geometry."""
    minx, miny, maxx, maxy = geom_wgs84.bounds
    return LocalFrame((minx + maxx) / 2.0, (miny + maxy) / 2.0)


def ellipse_polygon(
    mean: Sequence[float], cov: np.ndarray, z: float, n: int = 32, circumscribe: bool = True
) -> Polygon:
    """Polygon of the ellipse {p : (p-mean)^T cov^-1 (p-mean) <= z^2} in local metres.

    With ``circumscribe`` the polygon's edges lie outside the ellipse (vertices pushed out by
    1/cos(pi/n)), so the polygon is guaranteed to contain the whole ellipse.
    """
    evals, evecs = np.linalg.eigh(np.asarray(cov, dtype=float))
    evals = np.maximum(evals, 0.0)
    radii = z * np.sqrt(evals)
    if circumscribe:
        radii = radii / np.cos(np.pi / n)
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    unit = np.column_stack([np.cos(ang) * radii[0], np.sin(ang) * radii[1]])
    pts = unit @ evecs.T + np.asarray(mean, dtype=float)
    return Polygon(pts)


def segment(a: Sequence[float], b: Sequence[float]) -> LineString:
    return LineString([tuple(a), tuple(b)])
