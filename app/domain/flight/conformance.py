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
  ``max_gap_s`` apart, the silence counted from the departure at the earliest.

**On the pad** (before the schedule's departure D) the contract's volumes and schedule do not apply
yet: a report conforms when it lies in the take-off disc (``initial_radius_m`` plus the slack around
the route's origin, not above the contract's highest altitude); silence is no gap, so a silent flight
on the pad is Nonconforming at ``D + max_gap_s``, not before. Until ``D + departure_grace_s`` a report
still in the disc conforms; after it, a report in the disc that breaks the contract is ``not_departed``
(the reason: the aircraft has not taken off). Each violation says its ``phase``: "pad" (before the
departure, or not departed) or "air".

The slack is the reported horizontal accuracy when given, at least ``lateral_slack_m`` (position noise
must not raise alarms). The state machine is
:mod:`app.domain.flight.states`.

The off-nominal volumes of a Nonconforming or Contingent flight: :mod:`app.domain.flight.off_nominal`.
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
    departure_grace_s: float = 10.0  # on the pad in the take-off disc this long after the departure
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
    OFF_PAD = "off_pad"  # before the departure, outside the take-off disc (or above the band)
    NOT_DEPARTED = "not_departed"  # still in the take-off disc after the departure's grace


PAD, AIR = "pad", "air"  # the phase of a violation: before the take-off, or in flight


@dataclass(frozen=True)
class Violation:
    """One breach of the promise at ``time``; ``metres`` / ``seconds`` say by how much."""

    kind: ViolationKind
    time: float
    detail: str
    metres: float | None = None
    seconds: float | None = None
    phase: str = AIR  # PAD or AIR

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {
            "kind": self.kind.value,
            "time": self.time,
            "detail": self.detail,
            "phase": self.phase,
        }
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
    report before this batch, or the activation (the gap check starts from it, or from the departure
    when that is later; None: the first report has no gap)."""
    n = len(reports)
    if n == 0:
        return Check(())
    air: list[list[Violation]] = [[] for _ in range(n)]
    t, x, y, alt = reports.t, reports.x, reports.y, reports.alt
    slack_h = np.fmax(np.nan_to_num(reports.accuracy_h_m, nan=0.0), settings.lateral_slack_m)
    slack_v = np.fmax(np.nan_to_num(reports.accuracy_v_m, nan=0.0), settings.vertical_slack_m)
    _check_volumes(t, x, y, alt, slack_h, slack_v, volumes, air)
    if promise.along_track_tolerance_m is not None:
        tol = max(float(promise.along_track_tolerance_m), float(promise.initial_radius_m))
        nominal = schedule.nominal_progress(t)
        progress = schedule.progress_of(x, y, nominal, window_m=3.0 * tol + 200.0)
        err = progress - nominal
        for i in np.flatnonzero(np.abs(err) > tol + slack_h):
            e = float(err[i])
            word = "ahead of" if e > 0 else "behind"
            air[i].append(
                Violation(
                    ViolationKind.SCHEDULE,
                    float(t[i]),
                    f"{abs(e):.1f} m {word} schedule (tolerance {tol:g} m)",
                    metres=abs(e),
                )
            )
    out = _pad_phase(reports, slack_h, slack_v, volumes, schedule, promise, settings, air)
    if check_gaps:
        dep = schedule.departure
        prev = np.concatenate([[previous_time if previous_time is not None else t[0]], t[:-1]])
        ref = np.maximum(prev, dep)  # on the pad silence is no gap: it counts from the departure
        for i in np.flatnonzero(t - ref > settings.max_gap_s):
            g = float(t[i] - ref[i])
            since = " since the departure" if prev[i] < dep else ""
            out[i].append(
                Violation(
                    ViolationKind.GAP,
                    float(t[i]),
                    f"no report for {g:.1f} s{since} (at most {settings.max_gap_s:g} s)",
                    seconds=g,
                    phase=PAD if prev[i] < dep else AIR,
                )
            )
    return Check(tuple(tuple(v) for v in out))


def _pad_phase(
    reports: Reports,
    slack_h: np.ndarray,
    slack_v: np.ndarray,
    volumes: Sequence[OperationalVolume],
    schedule: Schedule,
    promise: Promise,
    settings: ConformanceSettings,
    air: list[list[Violation]],
) -> list[list[Violation]]:
    """Each report's violations with the pad phase applied (module docstring): before the departure
    the take-off disc rule instead of ``air`` (the contract's violations), in the grace none for a
    report in the disc, after it ``not_departed`` for a report in the disc that breaks the contract."""
    t, alt = reports.t, reports.alt
    dep, grace = schedule.departure, settings.departure_grace_s
    ox, oy = schedule.waypoints[0]
    radius = float(promise.initial_radius_m)
    top = max((ov.altitude_upper_m for ov in volumes), default=math.inf)
    off_m = np.hypot(reports.x - ox, reports.y - oy) - radius
    in_disc = (off_m <= slack_h) & (alt <= top + slack_v)
    out: list[list[Violation]] = []
    for i in range(len(t)):
        ti = float(t[i])
        if ti < dep:
            if in_disc[i]:
                out.append([])
            elif off_m[i] > slack_h[i]:
                detail = f"{off_m[i]:.1f} m outside the take-off disc (radius {radius:g} m) before departure"
                out.append([Violation(ViolationKind.OFF_PAD, ti, detail, metres=float(off_m[i]), phase=PAD)])
            else:
                detail = f"altitude {alt[i]:.1f} m above the contract's band before the departure"
                out.append([Violation(ViolationKind.OFF_PAD, ti, detail, phase=PAD)])
        elif in_disc[i] and ti <= dep + grace:
            out.append([])
        elif in_disc[i] and air[i]:
            detail = f"not departed: on the pad {ti - dep:.1f} s after the departure (grace {grace:g} s)"
            out.append([Violation(ViolationKind.NOT_DEPARTED, ti, detail, seconds=ti - dep, phase=PAD)])
        else:
            out.append(air[i])
    return out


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


def gap_violation(
    last_report: float | None, since: float, now: float, max_gap_s: float, departure: float | None = None
) -> Violation | None:
    """The gap violation of an Activated flight at ``now``: no report since ``last_report`` (or since
    ``since``, the activation, when none came yet), nor since the ``departure`` when that is later
    (on the pad silence is no gap), for longer than ``max_gap_s``."""
    ref = last_report if last_report is not None else since
    on_pad = departure is not None and (last_report is None or last_report < departure)
    if departure is not None:
        ref = max(ref, departure)
    g = now - ref
    if g <= max_gap_s:
        return None
    since_txt = " since the departure: not seen taking off" if on_pad and ref == departure else ""
    return Violation(
        ViolationKind.GAP,
        now,
        f"no report for {g:.1f} s{since_txt} (at most {max_gap_s:g} s)",
        seconds=g,
        phase=PAD if on_pad else AIR,
    )
