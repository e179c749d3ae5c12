"""The verification's inputs and outputs as plain data: the fleet model, the contracts to fly, the
service's snapshot and the flown samples (WGS84 lon/lat, POSIX seconds, metres, m/s)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from app.verification.pairwise import VolumeFormatError, rfc3339_seconds


class VerificationError(RuntimeError):
    """The verification could not run (bad input, BlueSky failure)."""


@dataclass(frozen=True)
class FlightModel:
    """How the verification fleet flies (metres, seconds, m/s)."""

    aircraft_per_contract: int = 5
    position_sigma_m: float = 5.0  # Gaussian offset of the take-off position
    initial_radius_m: float = 30.0  # ... clipped to this disc
    speed_sigma_mps: float = 0.3  # Gaussian error on the cruise speed
    speed_redraw_s: float = 10.0  # ... redrawn this often
    # "uniform": the Monte-Carlo's own spread instead: each aircraft flies cruise + U(-spread, +spread),
    # drawn once for the whole flight, and takes off uniformly in the initial disc (position_sigma_m
    # and speed_sigma_mps are then unused). "gaussian": the Gaussian model above.
    spread: str = "gaussian"
    speed_spread_mps: float = 1.0
    # Schedule keeping (4D conformance, like an RTA): at each redraw the speed command also corrects the
    # along-track error (true position projected on the route, module docstring) against the nominal
    # schedule (cruise x time since departure) over this many seconds, within +- schedule_max_mps.
    # None: free flight, the error accumulates.
    schedule_tau_s: float | None = 30.0
    schedule_max_mps: float = 2.0
    sample_s: float = 1.0
    simdt_s: float = 0.25  # BlueSky step: finer than the Monte-Carlo's (module docstring)
    aircraft_type: str = "AMZN"
    seed: int = 0
    max_flight_s: float = 3600.0  # an aircraft still flying after this long is stopped and counted

    def __post_init__(self) -> None:
        if self.aircraft_per_contract < 1:
            raise VerificationError("aircraft_per_contract must be >= 1")
        if not (self.simdt_s > 0 and self.sample_s >= self.simdt_s):
            raise VerificationError("need 0 < simdt_s <= sample_s")
        if abs(self.sample_s / self.simdt_s - round(self.sample_s / self.simdt_s)) > 1e-9:
            raise VerificationError("sample_s must be a whole multiple of simdt_s")
        if min(self.position_sigma_m, self.initial_radius_m, self.speed_sigma_mps, self.speed_spread_mps) < 0:
            raise VerificationError("uncertainties must be >= 0")
        if self.spread not in ("gaussian", "uniform"):
            raise VerificationError("spread must be 'gaussian' or 'uniform'")

    def describe(self) -> str:
        """One sentence stating how this fleet flies, from its own fields (for reports)."""
        if self.spread == "uniform":
            how = (
                f"each takes off uniformly in a {self.initial_radius_m:g}-m disc and flies one speed, "
                f"cruise + U(-{self.speed_spread_mps:g}, +{self.speed_spread_mps:g}) m/s, for the whole "
                "flight"
            )
        else:
            how = (
                f"take-off offset Gaussian sigma {self.position_sigma_m:g} m (clipped to "
                f"{self.initial_radius_m:g} m), speed cruise + N(0, {self.speed_sigma_mps:g} m/s) redrawn "
                f"every {self.speed_redraw_s:g} s"
            )
        keep = (
            f"with schedule keeping (the speed command corrects the along-track error against cruise x t "
            f"over tau = {self.schedule_tau_s:g} s, within +-{self.schedule_max_mps:g} m/s, every "
            f"{self.speed_redraw_s:g} s)"
            if self.schedule_tau_s
            else "without schedule keeping (free flight: the along-track error accumulates)"
        )
        return (
            f"{self.aircraft_per_contract} {self.aircraft_type} per contract: {how}, {keep}; BlueSky step "
            f"{self.simdt_s:g} s, positions every {self.sample_s:g} s"
        )


@dataclass(frozen=True)
class ContractFlight:
    """One accepted contract to fly: route (WGS84 lon/lat), departure (POSIX s), speed, altitude, OVs."""

    operation_id: str
    waypoints: np.ndarray  # (n, 2) lon, lat
    departure: float
    cruise_speed_mps: float
    altitude_m: float
    volumes: list[dict[str, Any]]  # published F3548 Volume4D dicts
    turn_radius_m: float | None = None  # the stated flight model's (module docstring); None: 25-deg bank


@dataclass(frozen=True)
class Snapshot:
    """What the service publishes, as plain JSON: airspace, constraints, operations, accepted volumes."""

    airspace: dict[str, Any]
    constraints: list[dict[str, Any]]
    operations: list[dict[str, Any]]
    volumes: dict[str, list[dict[str, Any]]]  # operation id -> published F3548 Volume4Ds


@dataclass
class Samples:
    """Flown positions: one row per sample (contract index, aircraft index, POSIX t, lon, lat, alt m)."""

    contract: np.ndarray
    aircraft: np.ndarray
    t: np.ndarray
    lon: np.ndarray
    lat: np.ndarray
    alt: np.ndarray
    unfinished: int = 0


def parse_time(value: str) -> float:
    """RFC 3339 (with a zone) -> POSIX seconds."""
    try:
        return rfc3339_seconds(value)
    except VolumeFormatError as exc:
        raise VerificationError(str(exc)) from None
