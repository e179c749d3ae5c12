"""Operational volumes and contracts (the paper's equations 1-3), and 4D intersection.

Frames and units: ellipse means and covariances, and footprints, are in the airspace's local frame
(metres); times are POSIX seconds; altitudes are metres above the WGS84 ellipsoid (F3548 "W84").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from app.domain.flight.model import FlightModel
from app.domain.geo import ellipse_polygon


def overlaps(lo_a: float, hi_a: float, lo_b: float, hi_b: float) -> bool:
    """Open-interval overlap of [lo_a, hi_a] and [lo_b, hi_b]: intervals that only touch do not overlap."""
    return lo_a < hi_b and lo_b < hi_a


def intersects_4d(
    time_a: tuple[float, float],
    time_b: tuple[float, float],
    altitude_a: tuple[float, float],
    altitude_b: tuple[float, float],
    footprints: Callable[[], tuple[BaseGeometry, BaseGeometry] | None],
) -> bool:
    """The domain's one 4D intersection test: time first (POSIX s), then altitude (metres), then the
    footprints in one plane, built only when both intervals overlap (``footprints`` may return None when
    they are disjoint by a cheaper test). Touching footprints intersect."""
    if not (overlaps(*time_a, *time_b) and overlaps(*altitude_a, *altitude_b)):
        return False
    pair = footprints()
    return pair is not None and bool(shapely.intersects(pair[0], pair[1]))


@dataclass(frozen=True)
class Ellipse:
    """R_i at time t: the set {p : (p - mean)^T cov^-1 (p - mean) <= z^2}, with D_i = (cov, z).

    ``mean`` (metres, local frame), ``cov`` (2x2, m^2), ``z`` (dimensionless Mahalanobis radius).
    """

    t: float
    mean: tuple[float, float]
    cov: tuple[tuple[float, float], tuple[float, float]]
    z: float

    @property
    def cov_array(self) -> np.ndarray:
        return np.asarray(self.cov, dtype=float)

    def semi_axes(self) -> tuple[float, float, float]:
        """(major, minor, angle): semi-axis lengths in metres and the major axis angle (radians from +x)."""
        evals, evecs = np.linalg.eigh(self.cov_array)
        major = self.z * float(np.sqrt(max(evals[1], 0.0)))
        minor = self.z * float(np.sqrt(max(evals[0], 0.0)))
        angle = float(np.arctan2(evecs[1, 1], evecs[0, 1]))
        return major, minor, angle

    def area(self) -> float:
        """Area in m^2."""
        major, minor, _ = self.semi_axes()
        return float(np.pi * major * minor)

    def mahalanobis(self, points: np.ndarray) -> np.ndarray:
        """Mahalanobis distances of (n, 2) local points from the mean."""
        d = np.asarray(points, dtype=float).reshape(-1, 2) - np.asarray(self.mean)
        inv = np.linalg.inv(self.cov_array)
        return np.sqrt(np.einsum("ni,ij,nj->n", d, inv, d))

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Boolean mask: which (n, 2) local points lie inside the ellipse."""
        return self.mahalanobis(points) <= self.z

    def polygon(self, n: int = 32) -> Polygon:
        """A polygon (local metres) that contains the ellipse."""
        return ellipse_polygon(self.mean, self.cov_array, self.z, n=n, circumscribe=True)


@dataclass(frozen=True)
class OperationalVolume:
    """One time window of a contract: (R_k, T_k, D_k) and its published Volume4D form.

    ``footprint`` (local metres) contains every ellipse of the window; it, the altitude band and the
    time range are the safety truth that deconfliction checks.
    """

    time_start: float
    time_end: float
    footprint: Polygon
    altitude_lower_m: float
    altitude_upper_m: float
    ellipses: tuple[Ellipse, ...] = ()

    def overlaps_time(self, other: OperationalVolume) -> bool:
        return overlaps(self.time_start, self.time_end, other.time_start, other.time_end)

    def overlaps_altitude(self, other: OperationalVolume) -> bool:
        return overlaps(
            self.altitude_lower_m, self.altitude_upper_m, other.altitude_lower_m, other.altitude_upper_m
        )

    def intersects(self, other: OperationalVolume) -> bool:
        """4D intersection (:func:`intersects_4d`) of the footprints in local metres."""
        return intersects_4d(
            (self.time_start, self.time_end),
            (other.time_start, other.time_end),
            (self.altitude_lower_m, self.altitude_upper_m),
            (other.altitude_lower_m, other.altitude_upper_m),
            lambda: (self.footprint, other.footprint),
        )


@dataclass(frozen=True)
class Contract:
    """The ordered OVs of one operation (the paper's Xi) and the flight model they were made for."""

    ovs: tuple[OperationalVolume, ...]
    flight_model: FlightModel | None = None  # the promise (app.domain.flight.model); None: unstated

    @property
    def time_start(self) -> float:
        return self.ovs[0].time_start

    @property
    def time_end(self) -> float:
        return self.ovs[-1].time_end

    def mean_area_m2(self) -> float:
        return float(np.mean([ov.footprint.area for ov in self.ovs])) if self.ovs else 0.0
