"""Altitude layers by course: which altitude band a flight may use where (pure functions).

Frames and units: positions in the airspace's local frame (east/north metres), courses in degrees
clockwise from north, altitudes metres W84.

With ``L`` layers the default band [lo, hi] is split into L equal layers; a flight's layer is chosen
by its course origin -> destination (the local-frame bearing; L equal sectors of 360/L degrees, so
quadrantal for L = 4: [0, 90) -> layer 0, [90, 180) -> layer 1, ...). Flights whose courses differ
by a sector fly in different layers, so crossing traffic is separated vertically in cruise.

Climb and descent cross the lower layers, so near its endpoints a flight uses the *vicinity* band
[lo, layer_hi]; elsewhere its *cruise* band [layer_lo, layer_hi]. The rule (:class:`FlightBands`): a
volume whose footprint comes closer than ``vicinity_m`` to the origin or the destination has the
vicinity band. Planned legs and corridor pieces apply it conservatively, ``slack_m`` further out (the
OVs' footprint margin: an OV may reach that far outside its corridor), and a leg ``pad_m`` (the
corridor half-width) further still, so a vicinity OV always lies in a vicinity corridor piece.

Layer bands are adjacent (layer k's top is layer k+1's bottom); bands compare as open intervals
(touching ones do not overlap), the rule of the 4D intersection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

Band = tuple[float, float]


def course_deg(origin_xy: tuple[float, float], dest_xy: tuple[float, float]) -> float:
    """Bearing origin -> destination in the local frame, degrees clockwise from north in [0, 360)."""
    dx, dy = dest_xy[0] - origin_xy[0], dest_xy[1] - origin_xy[1]
    return math.degrees(math.atan2(dx, dy)) % 360.0


def layer_of(course: float, layers: int) -> int:
    """Layer index in [0, layers) of a course (degrees): ``layers`` equal sectors from north."""
    if layers < 1:
        raise ValueError("layers must be >= 1")
    k = int(math.floor((course % 360.0) / (360.0 / layers)))
    return min(max(k, 0), layers - 1)


def layer_band(band: Band, layers: int, k: int) -> Band:
    """Layer ``k`` of ``band`` (metres) split into ``layers`` equal layers, bottom first."""
    lo, hi = float(band[0]), float(band[1])
    h = (hi - lo) / layers
    return (lo + k * h, hi if k == layers - 1 else lo + (k + 1) * h)


@dataclass(frozen=True)
class FlightBands:
    """One flight's altitude bands (metres W84): ``vicinity`` within ``vicinity_m`` of its ``origin``
    or ``destination`` (local metres), ``cruise`` elsewhere. ``slack_m``: planned legs and corridor
    pieces count as vicinity this much further out (see the module docstring)."""

    cruise: Band
    vicinity: Band
    origin: tuple[float, float]
    destination: tuple[float, float]
    vicinity_m: float
    slack_m: float = 0.0

    @property
    def envelope(self) -> Band:
        """The whole band the flight may use (the operation's band): [lo, layer_hi]."""
        return (min(self.cruise[0], self.vicinity[0]), max(self.cruise[1], self.vicinity[1]))

    def band_for(self, near: bool) -> Band:
        return self.vicinity if near else self.cruise

    def _ends(self) -> np.ndarray:
        return np.array([self.origin, self.destination], dtype=float)

    def geometry_near(self, geom: BaseGeometry, extra_m: float = 0.0) -> bool:
        """Whether ``geom`` (local metres) comes closer than vicinity_m + extra_m to an endpoint."""
        d = shapely.distance(geom, shapely.points(self._ends()))
        return bool(np.min(d) < self.vicinity_m + extra_m)

    def band_of(self, geom: BaseGeometry) -> Band:
        """The rule on a footprint (an OV's): the vicinity band when it comes closer than vicinity_m."""
        return self.band_for(self.geometry_near(geom))

    def segments_near(self, p: np.ndarray, q: np.ndarray, pad_m: float = 0.0) -> np.ndarray:
        """(n,) whether segments p[i] -> q[i] (local metres) pass closer than
        vicinity_m + slack_m + pad_m to an endpoint (``pad_m``: the half-width buffered around them)."""
        p = np.asarray(p, dtype=float).reshape(-1, 2)
        q = np.asarray(q, dtype=float).reshape(-1, 2)
        reach = self.vicinity_m + self.slack_m + pad_m
        e = self._ends()[None]  # (1, 2 endpoints, 2)
        d = (q - p)[:, None]  # (n, 1, 2)
        a = e - p[:, None]  # (n, 2, 2): each endpoint from the segment's start
        dd = (d * d).sum(axis=2)  # (n, 1)
        t = np.clip((a * d).sum(axis=2) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)  # (n, 2)
        off = a - t[..., None] * d  # endpoint minus its closest point on the segment
        return ((off * off).sum(axis=2) < reach * reach).any(axis=1)


def flight_bands(
    band: Band,
    layers: int,
    origin_xy: tuple[float, float],
    dest_xy: tuple[float, float],
    vicinity_m: float,
    slack_m: float = 0.0,
) -> FlightBands | None:
    """The bands of a flight origin -> destination (local metres) in ``band`` split into ``layers``
    layers by course; None for one layer (the whole band everywhere: no layering)."""
    if layers <= 1:
        return None
    k = layer_of(course_deg(origin_xy, dest_xy), layers)
    cruise = layer_band(band, layers, k)
    return FlightBands(
        cruise=cruise,
        vicinity=(float(band[0]), cruise[1]),
        origin=(float(origin_xy[0]), float(origin_xy[1])),
        destination=(float(dest_xy[0]), float(dest_xy[1])),
        vicinity_m=float(vicinity_m),
        slack_m=float(slack_m),
    )
