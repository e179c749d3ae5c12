"""Leaner equivalents of BlueSky 1.1.1's hottest per-step functions, bit for bit the same results.

A step of a run of many contracts is numpy work on every aircraft; much of it computes values that
our fleets (lat/lon waypoints, no speed/altitude constraints, no RTA, no special turns, VNAV off,
rotorcraft) mask away. The replacements skip only such work and evaluate what
is kept with the same numpy operations in the same order, so every trace stays identical:

* :func:`autopilot_update` (``Autopilot.update``): the turn-speed and next-speed-constraint look-ahead
  (two speed conversions, two acceleration distances and a bearing/distance to the next turn) only
  when some aircraft can use them (VNAV speed, VNAV and LNAV on, and a turn waypoint or speed
  constraint ahead); otherwise their masks are all False and the selected speed is unchanged. Likewise
  the VNAV profile while no aircraft is in VNAV, the speed selections while no aircraft has a VNAV,
  turn or constraint speed, the cruise-speed resumption while none has a cruise speed, and the
  "back on the leg" test only for aircraft with an old turn speed. With the run's route tables
  (:func:`use_fleet`) its waypoint switching is vectorised (:mod:`app.adapters.bluesky_passing`);
* :func:`memo_last` (the atmosphere and airspeed conversions of :data:`MEMOISED`, pure functions of
  altitude and speed arrays): the last result is reused while the arguments are the same bit for bit
  (our fleets fly level at steady speeds: ~90 % of the calls), returned as fresh copies;
* :func:`rotor_limits` (``OpenAP.limits``): when every aircraft is a rotorcraft, BlueSky overwrites the
  fixed-wing CAS/Mach envelope of every aircraft with the rotor clipping, so only the latter is done.

:func:`install` puts them in place (after every ``bs.sim.reset()``; :func:`install_atmosphere` once per
process) only on the BlueSky version they mirror. The kinematics and the command selection have their
own module (:mod:`app.adapters.bluesky_kinematics`).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np

from app.adapters.bluesky_passing import passing_check

MIRRORED_VERSION = "1.1.1"
MEMOISED = ("vatmos", "vvsound", "vtas2cas", "vtas2mach", "vcas2tas", "vcasormach2tas")


def bluesky_version() -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("bluesky-simulator")
    except PackageNotFoundError:  # pragma: no cover - BlueSky installed otherwise
        return None


def supported() -> bool:
    """Whether the installed BlueSky is the version these functions mirror."""
    return bluesky_version() == MIRRORED_VERSION


def _key(value: Any) -> Any:
    """A bit-for-bit key of an argument: an array's dtype and bits (as unsigned integers: NaN and -0.0
    safe), or a number's type and bytes."""
    if type(value) is np.ndarray and value.dtype.itemsize in (1, 2, 4, 8):
        return value.dtype, value.view(f"u{value.dtype.itemsize}")
    return type(value), np.asarray(value).tobytes()


def _same(key: Any, value: Any) -> bool:
    """``value`` has the bit-for-bit key ``key`` (:func:`_key`)."""
    kind, bits = key
    if type(bits) is np.ndarray:
        if type(value) is not np.ndarray or value.dtype != kind or value.shape != bits.shape:
            return False
        return bool((bits == value.view(bits.dtype)).all())
    return type(value) is not np.ndarray and key == _key(value)


def _fresh(value: Any) -> Any:
    if isinstance(value, tuple):
        return tuple(_fresh(v) for v in value)
    return value.copy() if isinstance(value, np.ndarray) else value


def memo_last(fn: Any) -> Any:
    """``fn(*args)`` (a pure function of arrays and numbers) reusing its last result while the
    arguments are the same bit for bit; every result is a fresh copy (callers may write into it)."""
    last: list[Any] = []

    def memo(*args: Any) -> Any:
        if last and len(last[0]) == len(args) and all(map(_same, last[0], args)):
            return _fresh(last[1])
        out = fn(*args)
        last[:] = [tuple(_key(_fresh(a)) for a in args), _fresh(out)]
        return out

    memo.__wrapped__ = fn  # type: ignore[attr-defined]
    return memo


def autopilot_update(ap: Any, bs: Any, fleet: Any = None) -> None:
    """``Autopilot.update`` of BlueSky 1.1.1 (LNAV, VNAV guidance, speed selection) on autopilot
    ``ap``, skipping the look-ahead whose masks are all False (module docstring); with the run's
    ``fleet`` (:class:`~app.adapters.bluesky_fleet.Fleet`), its waypoint switching is vectorised
    (:func:`~app.adapters.bluesky_passing.passing_check`)."""
    from bluesky.tools import geo
    from bluesky.tools.aero import nm, vcas2tas, vcasormach2tas
    from bluesky.tools.misc import degto180
    from bluesky.traffic.autopilot import distaccel

    traf = bs.traf
    actwp = traf.actwp
    qdr, distinnm = geo.qdrdist(traf.lat, traf.lon, actwp.lat, actwp.lon)
    ap.qdr2wp = qdr
    ap.dist2wp = distinnm * nm
    if fleet is None:
        ap.wppassingcheck(qdr, ap.dist2wp)
    else:
        passing_check(ap, bs, fleet, qdr, ap.dist2wp)

    if _vnav_off(traf, ap):  # no VNAV anywhere: every mask below is False, the selections unchanged
        ap.swvnavvs = np.zeros(traf.ntraf, dtype=bool)
        ap.vnavvs = ap.vnavvs.copy()
        ap.vs = np.where(abs(traf.selvs) > 0.1, traf.selvs, ap.vsdef)
        ap.alt = traf.selalt.copy()
        traf.selalt = traf.selalt.copy()
    else:
        startdescorclimb = (actwp.nextaltco >= -0.1) * np.logical_or(
            (traf.alt > actwp.nextaltco)
            * np.logical_or((ap.dist2wp < ap.dist2vs + actwp.turndist), (np.logical_not(ap.swtod))),
            traf.alt < actwp.nextaltco,
        )
        ap.swvnavvs = traf.swvnav * np.where(
            traf.swlnav, startdescorclimb, ap.dist2wp <= np.maximum(0.1 * nm, actwp.turndist)
        )
        ap.vnavvs = np.where(ap.swvnavvs, actwp.vs, ap.vnavvs)
        selvs = np.where(abs(traf.selvs) > 0.1, traf.selvs, ap.vsdef)
        ap.vs = np.where(ap.swvnavvs, ap.vnavvs, selvs)
        ap.alt = np.where(ap.swvnavvs, actwp.nextaltco, traf.selalt)
        traf.selalt = np.where(ap.swvnavvs, actwp.nextaltco, traf.selalt)
    ap.trk = np.where(traf.swlnav, ap.qdr2wp, ap.trk)

    vnav_on = traf.swvnavspd * traf.swvnav * traf.swlnav
    swturnspd = actwp.nextturnidx >= 0
    turn_gate = swturnspd * vnav_on
    spd_gate = (actwp.nextspd > -990.0) * vnav_on
    if turn_gate.any():
        turntas = np.where(
            actwp.nextturnspd > 0.0, vcas2tas(actwp.nextturnspd, traf.alt), -1.0 + 0.0 * traf.tas
        )
        dxturnspdchg = distaccel(turntas, traf.tas, traf.perf.axmax)
    if spd_gate.any():
        nexttas = vcasormach2tas(actwp.nextspd, traf.alt)
        dxspdconchg = distaccel(traf.tas, nexttas, traf.perf.axmax)
    if swturnspd.any() or turn_gate.any():
        qdrturn, dist2turn = geo.qdrdist(traf.lat, traf.lon, actwp.nextturnlat, actwp.nextturnlon)
        ap.qdrturn = qdrturn
        dist2turn = dist2turn * nm
        ap.dist2turn = np.where(actwp.nextturnidx >= 0, dist2turn, 40075000)
    else:  # only read below, where every aircraft has no turn ahead: BlueSky's "no turn" distance
        ap.dist2turn = np.full(traf.ntraf, 40075000.0)
    if spd_gate.any():
        usenextspdcon = (ap.dist2wp < dxspdconchg) * (actwp.nextspd > -990.0) * vnav_on
    else:
        usenextspdcon = np.zeros(traf.ntraf, dtype=bool)
    if turn_gate.any():
        useturnspd = (
            np.logical_or(
                actwp.turntonextwp,
                (ap.dist2turn < (dxturnspdchg * 1.1 + np.maximum(actwp.turndist, actwp.nextturnrad))),
            )
            * swturnspd
            * traf.swvnavspd
            * traf.swvnav
            * traf.swlnav
        )
    else:
        useturnspd = np.zeros(traf.ntraf, dtype=bool)
    actwp.turntonextwp = traf.swlnav * np.logical_or(actwp.turntonextwp, useturnspd)

    # Old-turn speeds: the on-leg test only where an old turn speed is set (elsewhere it is masked).
    old = actwp.oldturnspd > 0.0
    io = np.flatnonzero(old)
    oncurrentleg_io = abs(degto180(traf.trk[io] - qdr[io])) < 2.0
    inoldturn = np.zeros(traf.ntraf, dtype=bool)
    inoldturn[io] = np.logical_not(oncurrentleg_io)
    oldturnspd = actwp.oldturnspd.copy()
    oldturnspd[io[oncurrentleg_io]] = -998.0
    actwp.oldturnspd = oldturnspd
    actwp.turnfromlastwp = np.logical_and(actwp.turnfromlastwp, inoldturn)
    if traf.swvnavspd.any() or useturnspd.any() or usenextspdcon.any():
        traf.selspd = np.where(
            useturnspd,
            actwp.nextturnspd,
            np.where(
                usenextspdcon,
                actwp.nextspd,
                np.where((actwp.spdcon >= 0) * traf.swvnavspd, actwp.spd, traf.selspd),
            ),
        )
        traf.selspd = np.where(
            np.logical_and(
                inoldturn * (actwp.oldturnspd > 0.0) * traf.swvnavspd * traf.swvnav * traf.swlnav,
                np.logical_not(useturnspd),
            ),
            actwp.oldturnspd,
            traf.selspd,
        )
    else:  # no VNAV speed, no turn or constraint speed: every mask above is False
        traf.selspd = traf.selspd.copy()
    oldinturn = ap.inturn
    ap.inturn = np.logical_or(useturnspd, inoldturn)
    if (ap.cruisespd > 0).any():  # else no aircraft has a cruise speed to resume
        justexitedturn = np.logical_and(oldinturn, np.logical_not(ap.inturn))
        usecruisespd = np.logical_and.reduce(
            (ap.cruisespd > 0, actwp.spd < 0, np.logical_not(usenextspdcon), justexitedturn)
        )
        traf.selspd = np.where(usecruisespd, ap.cruisespd, traf.selspd)
    ap.tas = vcasormach2tas(traf.selspd, traf.alt)


def _vnav_off(traf: Any, ap: Any) -> bool:
    """No aircraft in VNAV (BlueSky's masks of the VNAV profile all False) and the arrays that
    ``np.where`` would combine of one float dtype (so a copy is the same array)."""
    return (
        traf.swvnav.dtype == bool
        and not traf.swvnav.any()
        and ap.vnavvs.dtype == traf.actwp.vs.dtype == np.float64
        and traf.selalt.dtype == traf.actwp.nextaltco.dtype == np.float64
        and traf.selvs.dtype == ap.vsdef.dtype == np.float64
    )


def rotor_limits(perf: Any, original: Any, intent_v_tas: Any, intent_vs: Any, intent_h: Any, ax: Any) -> Any:
    """``OpenAP.limits``: allowed TAS (m/s), vertical speed (m/s) and altitude (m); for an all-rotorcraft
    traffic only the rotor clipping BlueSky applies last to every aircraft, else ``original``."""
    from bluesky.traffic.performance.openap import coeff

    if not len(perf.lifttype) or not np.all(perf.lifttype == coeff.LIFT_ROTOR):
        return original(intent_v_tas, intent_vs, intent_h, ax)
    allow_h = np.where(intent_h > perf.hmax, perf.hmax, intent_h)
    allow_v_tas = np.where((intent_v_tas < perf.vmin), perf.vmin, intent_v_tas)
    allow_v_tas = np.where((intent_v_tas > perf.vmax), perf.vmax, allow_v_tas)
    allow_vs = np.where((intent_vs < perf.vsmin), perf.vsmin, intent_vs)
    allow_vs = np.where((intent_vs > perf.vsmax), perf.vsmax, allow_vs)
    return allow_v_tas, allow_vs, allow_h


def install_atmosphere() -> bool:
    """Memoise BlueSky's :data:`MEMOISED` functions (module docstring) in the modules that call them."""
    if not supported():
        return False
    import bluesky.traffic.traffic as traffic_module
    from bluesky.tools import aero

    for name in MEMOISED:
        fn = getattr(aero, name)
        if hasattr(fn, "__wrapped__"):
            continue
        memo = memo_last(fn)
        setattr(aero, name, memo)
        if getattr(traffic_module, name, None) is fn:
            setattr(traffic_module, name, memo)
    return True


def install(bs: Any) -> bool:
    """Put the lean autopilot and limits in place on this process's traffic (after every reset)."""
    if not supported():
        return False
    from bluesky.core.entity import getproxied
    from bluesky.traffic.autopilot import Autopilot
    from bluesky.traffic.performance.openap.perfoap import OpenAP

    ap = getproxied(bs.traf.ap)
    if type(ap) is Autopilot:
        bs.traf.ap.__dict__["update"] = partial(autopilot_update, ap, bs)
    perf = getproxied(bs.traf.perf)
    if type(perf) is OpenAP:
        bs.traf.perf.__dict__["limits"] = partial(rotor_limits, perf, perf.limits)
    return True


def use_fleet(bs: Any, fleet: Any) -> bool:
    """Vectorise the lean autopilot's waypoint switching with the run's route tables (``fleet``, a
    :class:`~app.adapters.bluesky_fleet.Fleet` aligned with the traffic; after :func:`install`)."""
    from bluesky.core.entity import getproxied

    update = bs.traf.ap.__dict__.get("update")
    if not isinstance(update, partial) or update.func is not autopilot_update:
        return False
    bs.traf.ap.__dict__["update"] = partial(autopilot_update, getproxied(bs.traf.ap), bs, fleet)
    return True
