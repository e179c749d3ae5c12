"""Shared helpers for the Monte-Carlo tests: a hand-made route and a simulation job along it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.domain.contracts.simulation import MonteCarloSettings, SimulationJob
from app.domain.geo import LocalFrame

FRAME = LocalFrame(-77.03, 38.88)


@dataclass(frozen=True)
class HandRoute:
    """A route given by its waypoints (local metres), departure (POSIX s) and cruise speed (m/s)."""

    waypoints: np.ndarray
    departure: float = 1.8e9
    cruise_speed_mps: float = 15.0


def hand_job(points, **settings) -> SimulationJob:
    """A simulation job along ``points`` (local metres) with MonteCarloSettings(**settings)."""
    return SimulationJob.from_route(
        HandRoute(np.asarray(points, float)), FRAME, MonteCarloSettings(**settings)
    )
