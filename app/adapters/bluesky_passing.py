"""BlueSky 1.1.1's waypoint switching (``Autopilot.wppassingcheck``) for all aircraft at once, bit for bit.

BlueSky finds the aircraft that reached their active waypoint with a vectorised test
(``ActiveWaypoint.reached``, here :func:`reached_waypoint`: the same with one bearing test only where it
is not masked) and then, in a Python loop, one aircraft at a time, fetches the next
waypoint from the aircraft's route (``Route.getnextwp`` and ``getnextturnwp``), computes the bearing and
distance to it (``geo.qdrdist`` on scalars), its fly-by turn (``ActiveWaypoint.calcturn``) and the VNAV
profile (``Autopilot.ComputeVNAV``): ~0.1 ms per switching aircraft, ~8 % of a run of 32 metro contracts.

:func:`passing_check` does the same for every switching aircraft of one step with the same numpy
operations on index arrays, reading the next waypoint from the run's route tables
(:class:`~app.adapters.bluesky_fleet.Fleet`: every route's waypoint columns, aligned with BlueSky's
aircraft). Each aircraft's update in BlueSky's loop reads and writes only that aircraft's entries, so
the order of the loop does not matter. It covers what our fleets fly, **plain** routes (lat/lon
waypoints, no fly-turn waypoints, no waypoint stack commands, no runway waypoints) with no RTA and no
VNAV altitude profile to compute on the next leg; when any switching aircraft is outside that, the step
runs BlueSky's own method instead (before touching any state). Only the bookkeeping of each route's
active index (``Route.iactwp``, read elsewhere) stays a loop over the switching aircraft.

Units: BlueSky's (degrees, metres, m/s, nautical miles from ``qdrdist``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

# How many steps took the vectorised switching and how many BlueSky's own (tests, profiling).
STATS = {"vectorised": 0, "fallback": 0}

# Route columns read by the switching (``Route.wp<name>``), besides lat/lon and the guidance columns.
PASSING_KEYS = ("alt", "spd", "flyby", "turnhdgr")


def plain_route(route: Any) -> bool:
    """Whether a BlueSky route is one :func:`passing_check` handles (module docstring)."""
    return (
        not any(route.wpflyturn)
        and not any(route.wpstack)
        and 5 not in route.wptype
        and not route.flag_landed_runway
    )


def passing_check(ap: Any, bs: Any, fleet: Any, qdr: np.ndarray, dist: np.ndarray) -> None:
    """``Autopilot.wppassingcheck(qdr, dist)`` of BlueSky 1.1.1 on autopilot ``ap`` (the proxied object):
    vectorised over the switching aircraft when all of them fly plain routes of ``fleet`` (module
    docstring), else BlueSky's own. ``qdr`` (deg) and ``dist`` (m, ``ap.dist2wp``) are updated in place
    as BlueSky does."""
    from bluesky.tools import geo
    from bluesky.tools.aero import g0, nm
    from bluesky.tools.misc import degto180
    from bluesky.traffic.autopilot import Autopilot

    traf = bs.traf
    actwp = traf.actwp
    reached = reached_waypoint(bs, qdr, dist, degto180)
    ap.idxreached = reached
    if len(reached):
        routes = ap.route
        last = actwp.swlastwp[reached].astype(bool)
        nxt = reached[~last]
        k_old = np.fromiter((routes[i].iactwp for i in nxt.tolist()), dtype=np.int64, count=len(nxt))
        w = fleet.w
        row = fleet.wbase[nxt] + k_old + 1
        ok = (
            len(fleet.plain) == traf.ntraf
            and bool(fleet.plain[reached].all())
            and bool((k_old < fleet.nwp[nxt] - 1).all())
            and bool((w["torta"][row] < -90.0).all())
            and bool(((w["toalt"][row] < 0.0) | ~traf.swvnav[nxt]).all())
        )
        if not ok:
            STATS["fallback"] += 1
            Autopilot.wppassingcheck(ap, qdr, dist)
            return
        for i in nxt.tolist():
            routes[i].iactwp += 1
        _switch(ap, bs, fleet, reached, last, nxt, k_old + 1, row, qdr, geo, g0, nm, degto180)
    STATS["vectorised"] += 1
    ap.qdr2wp = qdr % 360.0
    # BlueSky's RTA guidance of the aircraft flying to an RTA waypoint (none on plain routes so far).
    for iac in np.where((actwp.torta > -99.0) * (actwp.spdcon < 0.0))[0]:
        iwp = ap.route[iac].iactwp
        if ap.route[iac].wprta[iwp] > -99.0:
            dist2go4rta = (
                geo.kwikdist(traf.lat[iac], traf.lon[iac], actwp.lat[iac], actwp.lon[iac]) * nm
                + ap.route[iac].wpxtorta[iwp]
            )
            ap.setspeedforRTA(iac, actwp.torta[iac], dist2go4rta)


def reached_waypoint(bs: Any, qdr: np.ndarray, dist: np.ndarray, degto180: Any) -> np.ndarray:
    """``ActiveWaypoint.reached(qdr, dist)`` of BlueSky 1.1.1: the indices of the aircraft that reached
    their active waypoint. The "flying away within 4 s of it" bearing test only where the aircraft is
    within 4 s of it (BlueSky masks it elsewhere)."""
    traf = bs.traf
    actwp = traf.actwp
    actwp.turndist = np.logical_or(actwp.flyby, actwp.flyturn) * actwp.turndist
    close2wp = dist / (np.maximum(0.0001, np.abs(traf.gs))) < 4.0
    near = np.flatnonzero(close2wp)
    tooclose2turn = np.zeros(len(close2wp), dtype=bool)
    tooclose2turn[near] = np.abs(degto180(traf.trk[near] % 360.0 - qdr[near] % 360.0)) > 90.0
    awayorpassed = np.logical_or(tooclose2turn, np.abs(degto180(qdr - actwp.curlegdir)) > 90.0)
    return np.where(traf.swlnav * np.logical_or(awayorpassed, dist < actwp.turndist))[0]


def _switch(
    ap: Any,
    bs: Any,
    fleet: Any,
    reached: np.ndarray,
    last: np.ndarray,
    nxt: np.ndarray,
    k: np.ndarray,
    row: np.ndarray,
    qdr: np.ndarray,
    geo: Any,
    g0: float,
    nm: float,
    degto180: Any,
) -> None:
    """BlueSky's loop body for the switching aircraft ``reached`` (``last``: on their last waypoint;
    ``nxt``: the others, now on route index ``k``, table rows ``row``)."""
    traf = bs.traf
    actwp = traf.actwp
    w = fleet.w
    actwp.spd[reached] = actwp.nextspd[reached]
    actwp.spdcon[reached] = actwp.nextspd[reached]
    done = reached[last]
    traf.swlnav[done] = False
    traf.swvnav[done] = False
    traf.swvnavspd[done] = False
    if not len(nxt):
        return
    i = nxt
    # Route.getnextwp (LNAV on: the route index was advanced) and Route.getnextturnwp (no turn ahead).
    lat, lon, alt = w["lat"][row], w["lon"][row], w["alt"][row]
    actwp.nextspd[i] = w["spd"][row]
    actwp.xtoalt[i] = w["xtoalt"][row]
    toalt = w["toalt"][row]
    actwp.xtorta[i] = w["xtorta"][row]
    actwp.torta[i] = w["torta"][row]
    flyby = w["flyby"][row]
    turnhdgr = w["turnhdgr"][row]
    actwp.next_qdr[i] = w["next_qdr"][row]
    actwp.swlastwp[i] = k == fleet.nwp[i] - 1
    actwp.nextturnlat[i] = 0.0
    actwp.nextturnlon[i] = 0.0
    actwp.nextturnspd[i] = -999.0
    actwp.nextturnrad[i] = -999.0
    actwp.nextturnhdgr[i] = -999
    actwp.nextturnidx[i] = -999.0
    traf.swvnav[i] = traf.swvnav[i] & traf.swlnav[i]
    actwp.lat[i] = lat
    actwp.lon[i] = lon
    actwp.flyby[i] = flyby.astype(int)
    q, distnmi = geo.qdrdist(traf.lat[i], traf.lon[i], actwp.lat[i], actwp.lon[i])
    qdr[i] = q
    ap.dist2wp[i] = distnmi * nm
    actwp.curlegdir[i] = qdr[i]
    actwp.curleglen[i] = ap.dist2wp[i]
    constrained = alt >= -0.01
    actwp.nextaltco[i] = np.where(constrained, alt, toalt)
    actwp.xtoalt[i[constrained]] = 0.0
    sel = traf.swvnavspd[i] & (actwp.spd[i] >= 0.0)
    traf.selspd[i[sel]] = actwp.spd[i[sel]]
    nq = actwp.next_qdr[i]
    local_next_qdr = np.where(nq < -900.0, qdr[i], nq)
    # ActiveWaypoint.calcturn, not a fly-turn: the default bank angle at the current TAS.
    turnbank = np.rad2deg(ap.bankdef[i])
    turnspd = traf.tas[i]
    turnrad = turnspd**2 / (g0 * np.tan(np.deg2rad(turnbank)))
    turndist = np.abs(
        turnrad * np.tan(np.radians(0.5 * np.abs(degto180(qdr[i] % 360.0 - local_next_qdr % 360.0))))
    )
    actwp.turndist[i] = np.where(flyby != 0, turndist, 0.0)
    actwp.oldturnspd[i] = actwp.turnspd[i]
    actwp.flyturn[i] = False
    actwp.turnrad[i] = turnrad
    actwp.turnhdgr[i] = turnhdgr
    ap.turnphi[i] = np.deg2rad(turnbank)
    actwp.turnfromlastwp[i] = actwp.turntonextwp[i]
    actwp.turntonextwp[i] = False
    actwp.turnspd[i] = -990.0
    # Autopilot.ComputeVNAV: no RTA ahead and no altitude profile to fly (checked by the caller).
    ap.dist2vs[i] = -999999.0
