"""The planner's result types: :class:`Route` and the :class:`NoRoute` exception."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.domain.geo import LocalFrame


@dataclass(frozen=True, eq=False)
class Route:
    """A planned route in the airspace's local frame.

    ``waypoints`` (n, 2) local metres, first the origin, last the destination. ``eta`` (n,) POSIX seconds at
    cruise speed; ``eta_early`` / ``eta_late`` the earliest / latest time at each waypoint by ``band``.
    ``expanded`` counts A* expansions; ``seconds`` is the planning wall time.
    """

    waypoints: np.ndarray
    eta: np.ndarray
    eta_early: np.ndarray
    eta_late: np.ndarray
    departure: float
    cruise_speed_mps: float
    length_m: float
    expanded: int
    seconds: float
    band: EtaBand | None = None  # None: the plain band of eta_early / eta_late (routes from old records)

    def progress_bounds(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """(least, most) progress along the route (m, within [0, length]) at POSIX time(s) t."""
        t = np.asarray(t, dtype=float)
        if self.band is None:
            dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.waypoints, axis=0).T))])
            lo, hi = np.interp(t, self.eta_late, dist), np.interp(t, self.eta_early, dist)
        else:
            rel = t - self.departure
            lo, hi = self.band.progress_low(rel), self.band.progress_high(rel)
        return np.clip(lo, 0.0, self.length_m), np.clip(hi, 0.0, self.length_m)

    def waypoints_wgs84(self, frame: LocalFrame) -> list[list[float]]:
        """The waypoints as [[lon, lat], ...] in WGS84 degrees."""
        return frame.coords_to_wgs84(self.waypoints)

    @property
    def arrival(self) -> float:
        """ETA at the destination at cruise speed (POSIX seconds)."""
        return float(self.eta[-1])

    @property
    def duration_s(self) -> float:
        return float(self.eta[-1] - self.departure)


class NoRoute(Exception):
    """No conflict-free route exists (or none was found within the time budget); ``reason`` says why."""

    def __init__(
        self, reason: str, expanded: int = 0, seconds: float = 0.0, departure_blocked: bool = False
    ) -> None:
        super().__init__(reason)
        self.reason = reason
        self.expanded = expanded
        self.seconds = seconds
        self.departure_blocked = departure_blocked  # no route at this departure, whatever the detour


@dataclass(frozen=True)
class EtaBand:
    """Where a flight can be along its route, ``t`` seconds after departure (metres along the route).

    Nominal progress is ``v t`` (cruise speed v). The speed uncertainty u lets the aircraft drift ahead or
    behind by ``u t``; schedule keeping (a 4D-conformant operator) bounds the drift at ``tolerance_m``:
    progress lies in ``[v t - b(t), v t + b(t)]`` with ``b(t) = min(u t, tolerance_m)``. An infinite
    tolerance is the plain speed band ``[(v - u) t, (v + u) t]``.
    """

    cruise_mps: float
    uncertainty_mps: float
    tolerance_m: float = math.inf

    def __post_init__(self) -> None:
        if not (self.cruise_mps > self.uncertainty_mps >= 0):
            raise ValueError("the cruise speed must exceed the speed uncertainty (>= 0)")
        if not self.tolerance_m >= 0:
            raise ValueError("tolerance_m must be >= 0")

    def _drift(self, t: np.ndarray) -> np.ndarray:
        return np.minimum(self.uncertainty_mps * np.maximum(t, 0.0), self.tolerance_m)

    def progress_low(self, t: np.ndarray | float) -> np.ndarray:
        """Least progress (m, >= 0) at t s after departure."""
        t = np.asarray(t, dtype=float)
        return np.maximum(self.cruise_mps * t - self._drift(t), 0.0)

    def progress_high(self, t: np.ndarray | float) -> np.ndarray:
        """Most progress (m, >= 0) at t s after departure."""
        t = np.asarray(t, dtype=float)
        return np.maximum(self.cruise_mps * t + self._drift(t), 0.0)

    def _knee(self) -> float:
        """Time (s) at which the drift reaches the tolerance."""
        u = self.uncertainty_mps
        return math.inf if u == 0 else self.tolerance_m / u

    def earliest(self, s: np.ndarray | float) -> np.ndarray:
        """Earliest time (s after departure) at which progress s metres can be reached."""
        s = np.asarray(s, dtype=float)
        v, u, knee = self.cruise_mps, self.uncertainty_mps, self._knee()
        if math.isinf(knee):
            return s / (v + u)
        return np.where(s <= (v + u) * knee, s / (v + u), (s - self.tolerance_m) / v)

    def latest(self, s: np.ndarray | float) -> np.ndarray:
        """Latest time (s after departure) at which the aircraft can still be at progress s metres."""
        s = np.asarray(s, dtype=float)
        v, u, knee = self.cruise_mps, self.uncertainty_mps, self._knee()
        if math.isinf(knee):
            return s / (v - u)
        return np.where(s <= (v - u) * knee, s / (v - u), (s + self.tolerance_m) / v)


def eta_profile(
    waypoints: np.ndarray,
    departure: float,
    cruise_speed_mps: float,
    uncertainty_mps: float,
    tolerance_m: float = math.inf,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cumulative distance (m) and ETA arrays (cruise, early, late) in POSIX seconds along waypoints."""
    wp = np.asarray(waypoints, dtype=float)
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))])
    band = EtaBand(cruise_speed_mps, uncertainty_mps, tolerance_m)
    eta = departure + dist / cruise_speed_mps
    early = departure + band.earliest(dist)
    late = departure + band.latest(dist)
    return dist, eta, early, late
