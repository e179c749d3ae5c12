"""Off-nominal volumes of a Nonconforming or Contingent flight (F3548), local metres, POSIX s, metres W84.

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

import numpy as np
import shapely

from app.domain.flight.conformance import ConformanceSettings
from app.domain.volumes import OperationalVolume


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
