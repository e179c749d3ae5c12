"""BlueSky 1.1.1's kinematics step (``Traffic.update_airspeed``, ``update_groundspeed``, ``update_pos``)
with the vertical work of level fleets skipped, bit for bit the same state.

Our fleets fly level at their layer's altitude (no altitude or vertical-speed commands), so in most
steps every aircraft has zero vertical speed and its autopilot altitude equal to its altitude. Then
BlueSky's altitude capture finds nothing to do: ``swaltsel`` is False, the target and new vertical
speeds and the vertical acceleration are zero, and the new altitude is the autopilot's
(``np.where(swaltsel, round(alt + vs dt, 6), alt_ap)``). :func:`update_airspeed` and :func:`update_pos`
test that (four array comparisons) and set those arrays directly; otherwise, and for every horizontal
quantity, they evaluate BlueSky's expressions unchanged. :func:`update_groundspeed` is BlueSky's without
the accumulated propulsive work (``Traffic.work``, an energy tally nothing in a run reads: it is not in
any trace; like the display trails, left unupdated). :func:`aporasas_update` hands the autopilot's
commands on when no conflict resolution is active (BlueSky's masks all False).

:func:`install` puts them on the traffic object after every reset, only on the BlueSky version they
mirror. Units: BlueSky's (m, m/s, degrees, s).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np


def _level(traf: Any, delta_alt: np.ndarray) -> bool:
    """No aircraft climbs, descends or has an altitude to capture (module docstring)."""
    return bool(
        not delta_alt.any()
        and not traf.vs.any()
        and np.isfinite(traf.aporasas.vs).all()
        and traf.vs.dtype == delta_alt.dtype == np.float64
    )


def update_airspeed(traf: Any, bs: Any) -> None:
    """``Traffic.update_airspeed``: speed, heading and (unless level, module docstring) vertical speed."""
    import bluesky.traffic.traffic as tm

    simdt = bs.sim.simdt
    delta_spd = traf.aporasas.tas - traf.tas
    need_ax = np.abs(delta_spd) > np.abs(simdt * traf.perf.axmax)
    traf.ax = need_ax * np.sign(delta_spd) * traf.perf.axmax
    traf.tas = np.where(need_ax, traf.tas + traf.ax * simdt, traf.aporasas.tas)
    traf.cas = tm.vtas2cas(traf.tas, traf.alt)
    traf.M = tm.vtas2mach(traf.tas, traf.alt)

    turnrate = np.degrees(
        tm.g0
        * np.tan(np.where(traf.ap.turnphi > traf.eps * traf.eps, traf.ap.turnphi, traf.ap.bankdef))
        / np.maximum(traf.tas, traf.eps)
    )
    delhdg = (traf.aporasas.hdg - traf.hdg + 180) % 360 - 180
    traf.swhdgsel = np.abs(delhdg) > np.abs(simdt * turnrate)
    traf.hdg = (
        np.where(traf.swhdgsel, traf.hdg + simdt * turnrate * np.sign(delhdg), traf.aporasas.hdg) % 360.0
    )

    delta_alt = traf.aporasas.alt - traf.alt
    if _level(traf, delta_alt):
        traf.swaltsel = np.zeros(traf.ntraf, dtype=bool)
        traf.az = np.zeros(traf.ntraf)
        traf.vs = np.zeros(traf.ntraf)
        return
    traf.swaltsel = np.abs(delta_alt) > 1.05 * np.maximum(
        np.abs(simdt * traf.aporasas.vs), np.abs(simdt * traf.vs)
    )
    target_vs = traf.swaltsel * np.sign(delta_alt) * np.abs(traf.aporasas.vs)
    delta_vs = target_vs - traf.vs
    need_az = np.abs(delta_vs) > 300 * tm.fpm
    traf.az = need_az * np.sign(delta_vs) * (300 * tm.fpm)
    traf.vs = np.where(need_az, traf.vs + traf.az * simdt, target_vs)
    traf.vs = np.where(np.isfinite(traf.vs), traf.vs, 0)


def update_groundspeed(traf: Any, bs: Any, original: Any) -> None:
    """``Traffic.update_groundspeed`` without wind (else ``original``), without the work tally."""
    if traf.wind.winddim != 0:
        original()
        return
    traf.gsnorth = traf.tas * np.cos(np.radians(traf.hdg))
    traf.gseast = traf.tas * np.sin(np.radians(traf.hdg))
    traf.gs = traf.tas
    traf.trk = traf.hdg
    traf.windnorth[:], traf.windeast[:] = 0.0, 0.0


def update_pos(traf: Any, bs: Any) -> None:
    """``Traffic.update_pos``: with no altitude capture anywhere the new altitude is the autopilot's."""
    import bluesky.traffic.traffic as tm

    simdt = bs.sim.simdt
    if traf.swaltsel.dtype == bool and not traf.swaltsel.any() and traf.alt.dtype == traf.aporasas.alt.dtype:
        traf.alt = traf.aporasas.alt.copy()
    else:
        traf.alt = np.where(traf.swaltsel, np.round(traf.alt + traf.vs * simdt, 6), traf.aporasas.alt)
    traf.lat = traf.lat + np.degrees(simdt * traf.gsnorth / tm.Rearth)
    traf.coslat = np.cos(np.deg2rad(traf.lat))
    traf.lon = traf.lon + np.degrees(simdt * traf.gseast / traf.coslat / tm.Rearth)
    traf.distflown += traf.gs * simdt


def aporasas_update(pilot: Any, bs: Any, original: Any) -> None:
    """``APorASAS.update`` (the commands to follow: autopilot's or conflict resolution's): without wind
    and with no resolution channel active anywhere, the autopilot's (BlueSky's ``np.where`` of all-False
    masks: the same values), else ``original``."""
    traf = bs.traf
    cr, ap = traf.cr, traf.ap
    if (
        traf.wind.winddim > 0
        or cr.hdgactive.any()
        or cr.tasactive.any()
        or cr.altactive.any()
        or cr.vsactive.any()
        or any(getattr(cr, k).dtype != getattr(ap, k).dtype for k in ("trk", "tas", "alt", "vs"))
    ):
        original()
        return
    pilot.trk = ap.trk.copy()
    pilot.tas = ap.tas.copy()
    pilot.alt = ap.alt.copy()
    pilot.vs = np.abs(ap.vs)
    pilot.hdg = pilot.trk % 360.0


def install(bs: Any) -> bool:
    """Put the kinematics in place on this process's traffic (after every reset; BlueSky 1.1.1 only)."""
    from bluesky.core.entity import getproxied
    from bluesky.traffic.aporasas import APorASAS
    from bluesky.traffic.traffic import Traffic

    from app.adapters.bluesky_lean import supported

    traf = getproxied(bs.traf)
    if not supported() or type(traf) is not Traffic:
        return False
    traf.__dict__["update_airspeed"] = partial(update_airspeed, traf, bs)
    original = partial(Traffic.update_groundspeed, traf)
    traf.__dict__["update_groundspeed"] = partial(update_groundspeed, traf, bs, original)
    traf.__dict__["update_pos"] = partial(update_pos, traf, bs)
    pilot = traf.aporasas
    if type(pilot) is APorASAS:
        pilot.__dict__["update"] = partial(aporasas_update, pilot, bs, partial(APorASAS.update, pilot))
    return True
