"""The flight model a contract is generated for: the promise its operator makes (issue 12, issue 13).

A contract's OVs contain, with the stated inclusion ``x``, the 1-Hz positions of aircraft that fly
*this* model. A conformance monitor checks telemetry against exactly this promise, and the contract's
accuracy test flies an independent fleet of it continuously.

Units: metres, seconds, m/s; altitudes are metres above the WGS84 ellipsoid ("W84").

Fields
------
``name``
    the contract mode it was made in: ``"paper"`` (paper-faithful), ``"sound"``, ``"service"``, or any
    label a caller gives.
``speed_mode``
    ``"uniform"``: each aircraft flies one true airspeed drawn uniformly from
    ``[speed_min_mps, speed_max_mps]``; ``nominal_speed_mps`` is the planner's cruise speed (the ETA
    profile). Use :meth:`speed_spread_mps` for the half-width.
``initial_radius_m``
    the take-off position lies uniformly in a disc of this radius around the route's first waypoint.
``schedule_keeping`` and ``along_track_tolerance_m``
    with schedule keeping the aircraft keeps its along-route progress within
    ``along_track_tolerance_m`` of ``nominal_speed_mps x (t - departure)`` (4D conformance); without
    it the tolerance is None (free flight: the along-track error grows with the speed error).
``altitude_lower_m``/``altitude_upper_m``
    the altitude band it flies in (W84).
``inclusion``
    x: the share of the aircraft's positions, while flying, that the OVs promise to contain.
``window_s``
    the OV window length (the paper's t_d for the OVs).
``turn_radius_m``
    turns no wider than this: the aircraft banks as much as a turn of this radius needs at its speed
    (``max(25 deg, atan(v^2 / (g r)))``), so it flies the route's corner arcs; None: BlueSky's 25-deg
    bank (turn radius v^2 / (g tan 25 deg): 197 m at 30 m/s). Models stored before this field existed
    have no key and mean None.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from typing import Any

SPEED_MODES = ("uniform",)


class FlightModelError(ValueError):
    """An inconsistent flight model."""


@dataclass(frozen=True)
class FlightModel:
    """The promise of one contract (see the module docstring for every field)."""

    name: str
    speed_mode: str
    nominal_speed_mps: float
    speed_min_mps: float
    speed_max_mps: float
    initial_radius_m: float
    schedule_keeping: bool
    along_track_tolerance_m: float | None
    altitude_lower_m: float
    altitude_upper_m: float
    inclusion: float
    window_s: float
    turn_radius_m: float | None = None

    def __post_init__(self) -> None:
        problems = []
        if self.speed_mode not in SPEED_MODES:
            problems.append(f"speed_mode must be one of {SPEED_MODES}")
        nums = [
            "nominal_speed_mps",
            "speed_min_mps",
            "speed_max_mps",
            "initial_radius_m",
            "altitude_lower_m",
            "altitude_upper_m",
            "inclusion",
            "window_s",
        ]
        if self.along_track_tolerance_m is not None:
            nums.append("along_track_tolerance_m")
        if self.turn_radius_m is not None:
            nums.append("turn_radius_m")
        bad = [n for n in nums if not math.isfinite(float(getattr(self, n)))]
        if bad:
            problems.append(f"not finite: {', '.join(bad)}")
        else:
            if not 0.0 < self.speed_min_mps <= self.speed_max_mps:
                problems.append("need 0 < speed_min_mps <= speed_max_mps")
            if not self.nominal_speed_mps > 0.0:
                problems.append("nominal_speed_mps must be > 0")
            if self.initial_radius_m < 0.0:
                problems.append("initial_radius_m must be >= 0")
            if self.altitude_lower_m > self.altitude_upper_m:
                problems.append("altitude_lower_m must be <= altitude_upper_m")
            if not 0.5 <= self.inclusion < 1.0:
                problems.append("inclusion must be in [0.5, 1)")
            if not self.window_s > 0.0:
                problems.append("window_s must be > 0")
            if self.turn_radius_m is not None and not self.turn_radius_m > 0.0:
                problems.append("turn_radius_m must be > 0")
        tol = self.along_track_tolerance_m
        if self.schedule_keeping and (tol is None or tol <= 0):
            problems.append("schedule keeping needs an along_track_tolerance_m > 0")
        if not self.schedule_keeping and self.along_track_tolerance_m is not None:
            problems.append("along_track_tolerance_m is only defined with schedule keeping")
        if problems:
            raise FlightModelError("; ".join(problems))

    @property
    def speed_spread_mps(self) -> float:
        """Half-width of the speed range (m/s)."""
        return (self.speed_max_mps - self.speed_min_mps) / 2.0

    def schedule_m(self, seconds_since_departure: float) -> float:
        """Nominal along-route progress (m) at that time: ``nominal_speed_mps x t``."""
        return self.nominal_speed_mps * float(seconds_since_departure)

    def describe(self) -> str:
        """One sentence stating the model from its own fields (for reports)."""
        keep = (
            f"with schedule keeping (along-track tolerance {self.along_track_tolerance_m:g} m of "
            f"{self.nominal_speed_mps:g} m/s x t)"
            if self.schedule_keeping
            else "in free flight (no schedule keeping)"
        )
        turns = (
            "BlueSky's 25-deg bank"
            if self.turn_radius_m is None
            else f"turns no wider than {self.turn_radius_m:g} m"
        )
        return (
            f"{self.name}: one speed per aircraft uniform in "
            f"{self.speed_min_mps:g}-{self.speed_max_mps:g} m/s, "
            f"take-off uniform in a {self.initial_radius_m:g}-m disc, {keep}, altitude "
            f"{self.altitude_lower_m:g}-{self.altitude_upper_m:g} m W84, inclusion x = {self.inclusion:g}, "
            f"{self.window_s:g}-s OVs, {turns}"
        )

    def to_json(self) -> dict[str, Any]:
        """A plain JSON object (every field, by name)."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any] | str) -> FlightModel:
        """The inverse of :meth:`to_json` (also accepts the JSON text). Unknown keys are an error; a
        missing ``turn_radius_m`` (models stored before it existed) is None."""
        d = json.loads(data) if isinstance(data, str) else dict(data)
        d.setdefault("turn_radius_m", None)
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        missing = sorted(names - set(d))
        if unknown or missing:
            raise FlightModelError(f"flight model: unknown keys {unknown}, missing keys {missing}")
        try:
            return cls(
                name=str(d["name"]),
                speed_mode=str(d["speed_mode"]),
                nominal_speed_mps=float(d["nominal_speed_mps"]),
                speed_min_mps=float(d["speed_min_mps"]),
                speed_max_mps=float(d["speed_max_mps"]),
                initial_radius_m=float(d["initial_radius_m"]),
                schedule_keeping=_bool(d["schedule_keeping"]),
                along_track_tolerance_m=(
                    None if d["along_track_tolerance_m"] is None else float(d["along_track_tolerance_m"])
                ),
                altitude_lower_m=float(d["altitude_lower_m"]),
                altitude_upper_m=float(d["altitude_upper_m"]),
                inclusion=float(d["inclusion"]),
                window_s=float(d["window_s"]),
                turn_radius_m=None if d["turn_radius_m"] is None else float(d["turn_radius_m"]),
            )
        except (TypeError, ValueError) as exc:
            if isinstance(exc, FlightModelError):
                raise
            raise FlightModelError(f"flight model: {exc}") from None


def _bool(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    raise FlightModelError("flight model: schedule_keeping must be a boolean")
