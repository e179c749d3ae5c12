"""The planner's result types: :class:`Route` and the :class:`NoRoute` exception."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.domain.geo import LocalFrame


@dataclass(frozen=True, eq=False)
class Route:
    """A planned route in the airspace's local frame.

    ``waypoints`` (n, 2) local metres, first the origin, last the destination. ``eta`` (n,) POSIX seconds at
    cruise speed; ``eta_early`` / ``eta_late`` at cruise speed plus / minus the speed uncertainty.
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

    def __init__(self, reason: str, expanded: int = 0, seconds: float = 0.0) -> None:
        super().__init__(reason)
        self.reason = reason
        self.expanded = expanded
        self.seconds = seconds


def eta_profile(
    waypoints: np.ndarray, departure: float, cruise_speed_mps: float, uncertainty_mps: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Cumulative distance (m) and ETA arrays (cruise, early, late) in POSIX seconds along waypoints."""
    wp = np.asarray(waypoints, dtype=float)
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))])
    eta = departure + dist / cruise_speed_mps
    early = departure + dist / (cruise_speed_mps + uncertainty_mps)
    late = departure + dist / (cruise_speed_mps - uncertainty_mps)
    return dist, eta, early, late
