"""Conformance monitoring of a flight against its contract's promise (F3548 Activated / Nonconforming).

Frames and units: positions are in the airspace's local metric frame (metres, x east, y north);
times POSIX seconds; altitudes metres above the WGS84 ellipsoid (W84); speeds m/s.

The contract promises (its :class:`Promise`, the flight model it was generated for) that the aircraft
keeps to its 4D schedule. A position report conforms when all of these hold:

* **volume**: it lies inside an OV valid at its time (``time_start <= t <= time_end``): footprint
  covers the point (within ``lateral_slack_m``) and the altitude is in the OV's band (within
  ``vertical_slack_m``);
* **schedule** (when the promise has schedule keeping): its along-track error, the progress of the
  point projected on the route minus the nominal progress (the route's cruise ETAs interpolated at t),
  is at most ``max(along_track_tolerance_m, initial_radius_m)`` plus the slack in absolute value;
* **gap**: while Activated, no two consecutive reports (or the last report and now) are more than
  ``max_gap_s`` apart.

The slack is the reported horizontal accuracy when given, at least ``lateral_slack_m`` (position noise
must not raise alarms). :func:`next_state` is the state machine: Activated -> Nonconforming on a
violation; Nonconforming -> Activated on a conforming report; Nonconforming -> Contingent after
``contingent_after_s`` of continuous non-conformance (or when the operator says so).

**Off-nominal volume rule** (:func:`off_nominal_volume`): when a flight is Nonconforming or Contingent
we no longer trust its schedule, only where it is and how fast it can go. From the latest report at
time t, position p, ground speed v (the larger of the reported ground speed and the cruise speed),
horizontal accuracy a_h and vertical accuracy a_v, over a stated horizon H, the volume is

* footprint: the disc of radius ``r = v * H + a_h + margin_m`` around p,
* time range: ``[t, t + H]``,
* altitude band: ``[alt - a_v - vertical_margin_m, alt + a_v + vertical_margin_m]``.

Everything the aircraft can reach in H seconds at that speed lies inside. It is refreshed
(:func:`needs_new_off_nominal`) once half the horizon has passed or the aircraft has moved more than
half the radius from the disc's centre, so a published volume always covers at least H/2 ahead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np
import shapely
from numpy.typing import ArrayLike

from app.domain.volumes import OperationalVolume


class Promise(Protocol):
    """What the monitor needs of the contract's promise (:class:`app.domain.flight.model.FlightModel`).

    ``along_track_tolerance_m`` None: no schedule keeping promised (no schedule check).
    ``initial_radius_m``: the take-off disc, so the along-track bound is never below it.
    """

    @property
    def along_track_tolerance_m(self) -> float | None: ...

    @property
    def initial_radius_m(self) -> float: ...


@dataclass(frozen=True)
class ConformanceSettings:
    """Tunables of the monitor (metres, seconds)."""

    lateral_slack_m: float = 5.0  # least horizontal slack (position noise); the reported accuracy if larger
    vertical_slack_m: float = 5.0
    max_gap_s: float = 10.0
    contingent_after_s: float = 60.0
    off_nominal_horizon_s: float = 60.0
    off_nominal_margin_m: float = 20.0
    off_nominal_vertical_margin_m: float = 10.0


class ViolationKind(StrEnum):
    NO_VALID_VOLUME = "no_valid_volume"  # no OV of the contract is valid at this time
    OUTSIDE_VOLUME = "outside_volume"  # valid OVs exist, none covers the point
    ALTITUDE = "altitude"  # valid OVs cover the point, none has the altitude
    SCHEDULE = "schedule"  # along-track error beyond the tolerance
    GAP = "gap"  # no report for longer than max_gap_s


@dataclass(frozen=True)
class Violation:
    """One breach of the promise at ``time``; ``metres`` / ``seconds`` say by how much."""

    kind: ViolationKind
    time: float
    detail: str
    metres: float | None = None
    seconds: float | None = None

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {"kind": self.kind.value, "time": self.time, "detail": self.detail}
        if self.metres is not None:
            out["metres"] = round(self.metres, 2)
        if self.seconds is not None:
            out["seconds"] = round(self.seconds, 2)
        return out


@dataclass(frozen=True)
class Reports:
    """A batch of position reports as arrays (local metres, POSIX s, metres W84), sorted by time.

    ``accuracy_h_m`` / ``ground_speed_mps`` entries may be NaN (not reported).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    alt: np.ndarray
    accuracy_h_m: np.ndarray
    accuracy_v_m: np.ndarray
    ground_speed_mps: np.ndarray

    @classmethod
    def of(
        cls,
        t: ArrayLike,
        x: ArrayLike,
        y: ArrayLike,
        alt: ArrayLike,
        accuracy_h_m: ArrayLike | None = None,
        accuracy_v_m: ArrayLike | None = None,
        ground_speed_mps: ArrayLike | None = None,
    ) -> Reports:
        n = np.size(t)
        nan = np.full(n, np.nan)

        def arr(v: ArrayLike | None) -> np.ndarray:
            return nan.copy() if v is None else np.asarray(v, dtype=float).reshape(n)

        order = np.argsort(np.asarray(t, dtype=float), kind="stable")
        return cls(*(arr(v)[order] for v in (t, x, y, alt, accuracy_h_m, accuracy_v_m, ground_speed_mps)))

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True, eq=False)
class Schedule:
    """The nominal 4D schedule: waypoints (n, 2) local metres and their cruise ETAs (n,) POSIX s."""

    waypoints: np.ndarray
    eta: np.ndarray

    def __post_init__(self) -> None:
        wp = np.asarray(self.waypoints, dtype=float).reshape(-1, 2)
        eta = np.asarray(self.eta, dtype=float).reshape(-1)
        if len(wp) < 2 or len(wp) != len(eta):
            raise ValueError("a schedule needs >= 2 waypoints and one ETA per waypoint")
        if np.any(np.diff(eta) < 0):
            raise ValueError("ETAs must not decrease along the route")
        object.__setattr__(self, "waypoints", wp)
        object.__setattr__(self, "eta", eta)
        d = np.hypot(*np.diff(wp, axis=0).T)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(d)]))

    @classmethod
    def from_cruise(cls, waypoints: np.ndarray, departure: float, cruise_speed_mps: float) -> Schedule:
        """Nominal progress at constant cruise speed from ``departure``."""
        wp = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))])
        return cls(wp, departure + cum / cruise_speed_mps)

    @property
    def length_m(self) -> float:
        return float(self._cum[-1])  # type: ignore[attr-defined]

    @property
    def departure(self) -> float:
        return float(self.eta[0])

    @property
    def arrival(self) -> float:
        return float(self.eta[-1])

    def nominal_progress(self, t: np.ndarray | float) -> np.ndarray:
        """Metres along the route the schedule asks for at POSIX time(s) t (clipped to [0, length])."""
        return np.interp(np.asarray(t, dtype=float), self.eta, self._cum)  # type: ignore[attr-defined]

    def point_at(self, progress_m: float) -> tuple[float, float]:
        """The route point (local metres) ``progress_m`` metres along it (clipped to the route)."""
        cum = self._cum  # type: ignore[attr-defined]
        return (
            float(np.interp(progress_m, cum, self.waypoints[:, 0])),
            float(np.interp(progress_m, cum, self.waypoints[:, 1])),
        )

    def progress_of(self, x: np.ndarray, y: np.ndarray, near: np.ndarray, window_m: float) -> np.ndarray:
        """Along-route metres of points (x, y): projection on the nearest leg among those that pass
        within ``window_m`` of progress ``near`` (so a route that doubles back is not confused).

        Projections are clipped to their leg, except behind the origin and beyond the destination (an
        aircraft 20 m short of the origin has progress -20).
        """
        wp = self.waypoints
        cum = self._cum  # type: ignore[attr-defined]
        a, b = wp[:-1], wp[1:]
        d = b - a
        seg = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        u = d / seg[:, None]
        px = np.asarray(x, dtype=float)[:, None] - a[None, :, 0]
        py = np.asarray(y, dtype=float)[:, None] - a[None, :, 1]
        along = px * u[None, :, 0] + py * u[None, :, 1]
        lo = np.zeros_like(along)
        lo[:, 0] = -np.inf
        hi = np.broadcast_to(seg[None, :], along.shape).copy()
        hi[:, -1] = np.inf
        along = np.clip(along, lo, hi)
        dist = np.hypot(px - along * u[None, :, 0], py - along * u[None, :, 1])
        near = np.asarray(near, dtype=float)[:, None]
        in_window = (cum[None, 1:] >= near - window_m) & (cum[None, :-1] <= near + window_m)
        dist = np.where(in_window, dist, np.inf)
        k = np.argmin(dist, axis=1)
        rows = np.arange(len(k))
        return cum[k] + along[rows, k]


@dataclass(frozen=True)
class Check:
    """The verdict on one batch: per-report violations (same order as the sorted batch)."""

    violations: tuple[tuple[Violation, ...], ...]

    @property
    def conforming(self) -> list[bool]:
        return [not v for v in self.violations]

    def all(self) -> list[Violation]:
        return [v for vs in self.violations for v in vs]


def check_reports(
    reports: Reports,
    volumes: Sequence[OperationalVolume],
    schedule: Schedule,
    promise: Promise,
    settings: ConformanceSettings,
    previous_time: float | None = None,
    check_gaps: bool = True,
) -> Check:
    """Check each report against the promise (module docstring). ``previous_time``: the last stored
    report before this batch (the gap check starts from it; None: the first report has no gap)."""
    n = len(reports)
    out: list[list[Violation]] = [[] for _ in range(n)]
    if n == 0:
        return Check(())
    t, x, y, alt = reports.t, reports.x, reports.y, reports.alt
    slack_h = np.fmax(np.nan_to_num(reports.accuracy_h_m, nan=0.0), settings.lateral_slack_m)
    slack_v = np.fmax(np.nan_to_num(reports.accuracy_v_m, nan=0.0), settings.vertical_slack_m)
    _check_volumes(t, x, y, alt, slack_h, slack_v, volumes, out)
    if promise.along_track_tolerance_m is not None:
        tol = max(float(promise.along_track_tolerance_m), float(promise.initial_radius_m))
        nominal = schedule.nominal_progress(t)
        progress = schedule.progress_of(x, y, nominal, window_m=3.0 * tol + 200.0)
        err = progress - nominal
        for i in np.flatnonzero(np.abs(err) > tol + slack_h):
            e = float(err[i])
            word = "ahead of" if e > 0 else "behind"
            out[i].append(
                Violation(
                    ViolationKind.SCHEDULE,
                    float(t[i]),
                    f"{abs(e):.1f} m {word} schedule (tolerance {tol:g} m)",
                    metres=abs(e),
                )
            )
    if check_gaps:
        prev = np.concatenate([[previous_time if previous_time is not None else t[0]], t[:-1]])
        for i in np.flatnonzero(t - prev > settings.max_gap_s):
            g = float(t[i] - prev[i])
            out[i].append(
                Violation(
                    ViolationKind.GAP,
                    float(t[i]),
                    f"no report for {g:.1f} s (at most {settings.max_gap_s:g} s)",
                    seconds=g,
                )
            )
    return Check(tuple(tuple(v) for v in out))


def _check_volumes(
    t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    alt: np.ndarray,
    slack_h: np.ndarray,
    slack_v: np.ndarray,
    volumes: Sequence[OperationalVolume],
    out: list[list[Violation]],
) -> None:
    n = len(t)
    inside = np.zeros(n, dtype=bool)
    any_valid = np.zeros(n, dtype=bool)
    foot_ok = np.zeros(n, dtype=bool)
    gap = np.full(n, np.inf)
    t_lo, t_hi = float(t.min()), float(t.max())
    for ov in volumes:
        if ov.time_end < t_lo or ov.time_start > t_hi:
            continue
        sel = np.flatnonzero((t >= ov.time_start) & (t <= ov.time_end) & ~inside)
        if not len(sel):
            continue
        any_valid[sel] = True
        hit = shapely.contains_xy(ov.footprint, x[sel], y[sel])
        miss = sel[~hit]
        if len(miss):
            d = shapely.distance(ov.footprint, shapely.points(x[miss], y[miss]))
            gap[miss] = np.minimum(gap[miss], d)
            hit = hit | np.isin(sel, miss[d <= slack_h[miss]])
        sel = sel[hit]
        foot_ok[sel] = True
        ok = (alt[sel] >= ov.altitude_lower_m - slack_v[sel]) & (
            alt[sel] <= ov.altitude_upper_m + slack_v[sel]
        )
        inside[sel[ok]] = True
    for i in np.flatnonzero(~inside):
        ti = float(t[i])
        if not any_valid[i]:
            out[i].append(Violation(ViolationKind.NO_VALID_VOLUME, ti, "no operational volume is valid now"))
        elif not foot_ok[i]:
            g = float(gap[i])
            out[i].append(
                Violation(
                    ViolationKind.OUTSIDE_VOLUME, ti, f"{g:.1f} m outside the operational volume", metres=g
                )
            )
        else:
            out[i].append(
                Violation(ViolationKind.ALTITUDE, ti, f"altitude {alt[i]:.1f} m outside the volume's band")
            )


def gap_violation(last_report: float | None, since: float, now: float, max_gap_s: float) -> Violation | None:
    """The gap violation of an Activated flight at ``now``: no report since ``last_report`` (or since
    ``since``, the activation, when none came yet) for longer than ``max_gap_s``."""
    ref = last_report if last_report is not None else since
    g = now - ref
    if g <= max_gap_s:
        return None
    return Violation(ViolationKind.GAP, now, f"no report for {g:.1f} s (at most {max_gap_s:g} s)", seconds=g)


# -------------------------------------------------------------------- the state machine


class FlightState(StrEnum):
    """The in-flight states the monitor moves between (F3548 names)."""

    ACTIVATED = "Activated"
    NONCONFORMING = "Nonconforming"
    CONTINGENT = "Contingent"


@dataclass(frozen=True)
class Transition:
    """The monitor's decision at ``time``: the state and when continuous non-conformance began."""

    state: FlightState
    nonconforming_since: float | None
    changed: bool
    time: float


def next_state(
    state: FlightState,
    nonconforming_since: float | None,
    conforming: bool,
    t: float,
    contingent_after_s: float,
    operator_contingent: bool = False,
) -> Transition:
    """One step of the monitor at time t (one report, or the janitor's gap check).

    Activated + violation -> Nonconforming (since t). Nonconforming + conforming -> Activated.
    Nonconforming for ``contingent_after_s`` or more (or ``operator_contingent``) -> Contingent.
    Contingent stays Contingent (only ending the operation leaves it).
    """
    if state is FlightState.CONTINGENT:
        return Transition(state, nonconforming_since, False, t)
    if operator_contingent:
        return Transition(
            FlightState.CONTINGENT, nonconforming_since if nonconforming_since is not None else t, True, t
        )
    if state is FlightState.ACTIVATED:
        if conforming:
            return Transition(state, None, False, t)
        return Transition(FlightState.NONCONFORMING, t, True, t)
    # Nonconforming
    if conforming:
        return Transition(FlightState.ACTIVATED, None, True, t)
    since = nonconforming_since if nonconforming_since is not None else t
    if t - since >= contingent_after_s:
        return Transition(FlightState.CONTINGENT, since, True, t)
    return Transition(state, since, False, t)


def run_batch(
    state: FlightState,
    nonconforming_since: float | None,
    check: Check,
    times: np.ndarray,
    contingent_after_s: float,
) -> list[Transition]:
    """Apply :func:`next_state` report by report; returns the transitions that changed the state."""
    out = []
    for vs, t in zip(check.violations, times, strict=True):
        tr = next_state(state, nonconforming_since, not vs, float(t), contingent_after_s)
        state, nonconforming_since = tr.state, tr.nonconforming_since
        if tr.changed:
            out.append(tr)
    return out


# -------------------------------------------------------------------- off-nominal volumes


def off_nominal_volume(
    t: float,
    x: float,
    y: float,
    altitude_m: float,
    speed_mps: float,
    settings: ConformanceSettings,
    accuracy_h_m: float = 0.0,
    accuracy_v_m: float = 0.0,
    segments: int = 32,
) -> OperationalVolume:
    """The off-nominal volume from the latest report (rule in the module docstring; local metres)."""
    if not all(math.isfinite(v) for v in (t, x, y, altitude_m, speed_mps)) or speed_mps < 0:
        raise ValueError("off-nominal volume needs a finite position, time and speed >= 0")
    h = settings.off_nominal_horizon_s
    r = speed_mps * h + max(accuracy_h_m, 0.0) + settings.off_nominal_margin_m
    # a regular polygon whose edges lie outside the circle (vertices pushed out by 1/cos(pi/n))
    big = r / math.cos(math.pi / segments)
    ang = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
    footprint = shapely.Polygon(np.column_stack([x + big * np.cos(ang), y + big * np.sin(ang)]))
    dz = max(accuracy_v_m, 0.0) + settings.off_nominal_vertical_margin_m
    return OperationalVolume(
        time_start=t,
        time_end=t + h,
        footprint=footprint,
        altitude_lower_m=altitude_m - dz,
        altitude_upper_m=altitude_m + dz,
    )


def needs_new_off_nominal(current: OperationalVolume | None, t: float, x: float, y: float) -> bool:
    """True when the published off-nominal volume no longer covers half a horizon ahead of (x, y, t)."""
    if current is None:
        return True
    half = (current.time_end - current.time_start) / 2.0
    if t >= current.time_end - half or t < current.time_start:
        return True
    c = current.footprint.centroid
    radius = math.sqrt(current.footprint.area / math.pi)
    return math.hypot(x - c.x, y - c.y) > radius / 2.0
