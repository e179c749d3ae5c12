"""The aircraft of one BlueSky run in bulk: routes, teleports and samples of every job at once.

Used by :class:`~app.adapters.bluesky_engine.Engine`. One :class:`Fleet` holds, aligned with BlueSky's
per-aircraft traffic arrays, each aircraft's job, its route's waypoint tables (every job's route
concatenated) and a guess of its active route index, so that a sample of a run of many jobs reads
BlueSky's arrays once for all of them and a chunk boundary teleports every re-injected aircraft of
every job in one vectorised call (BlueSky's state is per aircraft: the same numbers as job by job).

Units: BlueSky's (degrees lat/lon, metres, m/s, nautical miles where its API says so); the jobs' local
metres only through their frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from app.adapters.bluesky_passing import PASSING_KEYS, plain_route
from app.domain.contracts.simulation import ARRIVED, FleetState, SimulationJob

ROUTE_KEYS = ("lat", "lon", "leg_qdr", "next_qdr", "xtoalt", "toalt", "torta", "xtorta", *PASSING_KEYS)


def build_routes(engine: Any, job: SimulationJob, first: int, n: int) -> dict[str, np.ndarray]:
    """Route waypoints 1..n-1 of the job on aircraft ``first .. first + n - 1``; per-leg guidance data
    (:data:`ROUTE_KEYS`, one row per route waypoint) and whether the route is plain
    (:func:`~app.adapters.bluesky_passing.plain_route`).

    Built once on the first aircraft with ``Route.addwpt`` (~0.17 ms per waypoint) and copied to the
    others.
    """
    routes = engine.bs.traf.ap.route
    tmpl = routes[first]
    name = engine.bs.traf.id[first]
    for lon, lat in job.waypoints_lonlat[1:]:
        tmpl.addwpt(first, name, engine.Route.wplatlon, float(lat), float(lon), -999.0, -999.0)
    shared = {key: val for key, val in vars(tmpl).items() if key != "acid"}
    lists = [key for key, val in shared.items() if isinstance(val, list)]
    for i in range(first + 1, first + n):  # its own lists, the template's other values
        own = dict(shared)
        for key in lists:
            own[key] = list(shared[key])
        routes[i].__dict__.update(own)
    wlat = np.asarray(tmpl.wplat, dtype=float)
    wlon = np.asarray(tmpl.wplon, dtype=float)
    nwp = len(wlat)
    next_qdr = np.full(nwp, -999.0)
    if nwp > 1:
        q, _ = engine.geo.qdrdist(wlat[:-1], wlon[:-1], wlat[1:], wlon[1:])
        next_qdr[:-1] = q
    all_lon, all_lat = job.waypoints_lonlat[:, 0], job.waypoints_lonlat[:, 1]
    leg_qdr, _ = engine.geo.qdrdist(all_lat[:-1], all_lon[:-1], all_lat[1:], all_lon[1:])
    return {
        "leg_qdr": np.asarray(leg_qdr, dtype=float) % 360.0,
        "lat": wlat,
        "lon": wlon,
        "next_qdr": next_qdr,
        "xtoalt": np.asarray(tmpl.wpxtoalt, dtype=float),
        "toalt": np.asarray(tmpl.wptoalt, dtype=float),
        "torta": np.asarray(tmpl.wptorta, dtype=float),
        "xtorta": np.asarray(tmpl.wpxtorta, dtype=float),
        **{key: np.asarray(getattr(tmpl, "wp" + key)) for key in PASSING_KEYS},
        "plain": np.array(plain_route(tmpl)),
    }


def first_index(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """For each waypoint, the first index of a waypoint with the same lat/lon (itself, unless repeated)."""
    same = (lat[:, None] == lat[None, :]) & (lon[:, None] == lon[None, :])
    return np.argmax(same, axis=1).astype(np.int64)


class Fleet:
    """Every aircraft of one run: per-aircraft tables aligned with BlueSky's arrays (module docstring).

    ``sizes``: aircraft per job, in BlueSky order; ``legs``: each job's :func:`build_routes` data.
    """

    def __init__(
        self, jobs: Sequence[SimulationJob], legs: Sequence[dict[str, np.ndarray]], sizes: Sequence[int]
    ):
        nwp = np.array([len(leg["lat"]) for leg in legs], dtype=np.int64)
        for leg in legs:
            if any(len(leg[k]) != len(leg["lat"]) for k in ROUTE_KEYS):  # pragma: no cover - BlueSky contract
                raise ValueError("route tables of unequal lengths")
        self.legs = legs
        self.w = {k: np.concatenate([leg[k] for leg in legs]) for k in ROUTE_KEYS}
        wbase = np.concatenate([[0], np.cumsum(nwp)[:-1]]).astype(np.int64)
        self.first = np.concatenate([first_index(leg["lat"], leg["lon"]) for leg in legs])
        job = np.repeat(np.arange(len(jobs)), sizes)
        self.job = job  # per aircraft: its job
        self.wbase = wbase[job]  # per aircraft: its route's first row in the tables
        self.nwp = nwp[job]  # per aircraft: its route's waypoints
        self.k = np.zeros(len(job), dtype=np.int64)  # per aircraft: its active route index (a guess)
        end = np.array([j.waypoints_lonlat[-1] for j in jobs], dtype=float).reshape(-1, 2)
        self.end_lon, self.end_lat = end[job, 0], end[job, 1]
        self.cohort = np.ones(len(job), dtype=np.int64)
        self.plain = np.array([bool(leg["plain"]) for leg in legs], dtype=bool)[job]  # per aircraft

    def drop(self, idx: np.ndarray) -> None:
        """Forget aircraft ``idx`` (deleted from BlueSky)."""
        for name in ("job", "wbase", "nwp", "k", "end_lon", "end_lat", "cohort", "plain"):
            setattr(self, name, np.delete(getattr(self, name), idx))

    def active(self, traf: Any, offsets: np.ndarray) -> np.ndarray:
        """Route index + 1 (= waypoint index) of every aircraft's active waypoint, vectorised.

        The active waypoint's lat/lon in BlueSky's ``actwp`` are copies of the route's, so the first
        route waypoint with those coordinates is the active one: checked at each aircraft's guess and
        the next three waypoints, searched in its whole route where none matches, and read from
        ``Route.iactwp`` for every aircraft of a job where one matches no waypoint (never seen).
        """
        alat, alon = traf.actwp.lat, traf.actwp.lon
        wl, wo = self.w["lat"], self.w["lon"]
        ok = np.zeros(len(self.k), dtype=bool)
        todo = np.arange(len(self.k))
        for step in range(4):
            kk = np.minimum(self.k[todo] + step, self.nwp[todo] - 1)
            c = self.wbase[todo] + kk
            hit = (alat[todo] == wl[c]) & (alon[todo] == wo[c])
            self.k[todo[hit]] = kk[hit]
            ok[todo[hit]] = True
            todo = todo[~hit]
            if not len(todo):
                break
        lost: set[int] = set()
        for i in todo.tolist():
            seg = slice(int(self.wbase[i]), int(self.wbase[i] + self.nwp[i]))
            m = np.flatnonzero((wl[seg] == alat[i]) & (wo[seg] == alon[i]))
            if len(m):
                self.k[i] = m[0]
            else:
                lost.add(int(self.job[i]))
        out = self.first[self.wbase + self.k] + 1
        routes = traf.ap.route
        for j in sorted(lost):
            sl = slice(int(offsets[j]), int(offsets[j + 1]))
            out[sl] = np.fromiter((r.iactwp for r in routes[sl]), dtype=np.int64) + 1
        return out

    def sample(self, traf: Any, arrived: np.ndarray, offsets: np.ndarray) -> dict[str, np.ndarray]:
        """One sample of every aircraft (BlueSky order): lat, lon (degrees), alt (m), act (active
        waypoint index, :data:`ARRIVED` once arrived), tas (m/s) and cohort; arrived aircraft are
        parked on their last waypoint with zero speed."""
        act = np.full(len(arrived), ARRIVED, dtype=np.int64)
        fly = ~arrived
        act[fly] = self.active(traf, offsets)[fly]
        parked = act == ARRIVED
        lat = traf.lat.copy()
        lon = traf.lon.copy()
        lon[parked] = self.end_lon[parked]
        lat[parked] = self.end_lat[parked]
        return {
            "lat": lat,
            "lon": lon,
            "alt": traf.alt.copy(),
            "act": act,
            "tas": np.where(parked, 0.0, traf.tas),
            "cohort": self.cohort.copy(),
        }

    def teleport(
        self, engine: Any, moves: Sequence[tuple[SimulationJob, int, np.ndarray, FleetState]]
    ) -> None:
        """Teleport the aircraft of every (job, job index, aircraft indices, new state) in ``moves`` to
        their state and point each at its active waypoint: a vectorised ``Route.direct`` (lat/lon
        waypoints, no altitude/speed constraints, fly-by turns) for all of them at once."""
        moves = [m for m in moves if len(m[2])]
        if not moves:
            return
        bs, geo, aero = engine.bs, engine.geo, engine.aero
        traf, actwp, ap = bs.traf, bs.traf.actwp, bs.traf.ap
        idx = np.concatenate([m[2] for m in moves])
        active = np.concatenate([m[3].active for m in moves])
        speed = np.concatenate([m[3].speed for m in moves])
        lonlat = np.empty((len(idx), 2))
        by_frame: dict[int, list[int]] = {}
        for n, m in enumerate(moves):
            by_frame.setdefault(id(m[0].frame), []).append(n)
        starts = np.concatenate([[0], np.cumsum([len(m[2]) for m in moves])])
        for members in by_frame.values():
            rows = np.concatenate([np.arange(starts[n], starts[n + 1]) for n in members])
            xy = np.concatenate([moves[n][3].xy for n in members])
            lonlat[rows] = moves[members[0]][0].to_lonlat(xy)
        fly = active != ARRIVED
        nwp = self.nwp[idx]
        k = np.where(fly, active - 1, nwp - 1)  # route index (the route holds waypoints 1..n-1)
        self.k[idx] = k
        row = self.wbase[idx] + k
        alt = np.concatenate([np.full(len(m[2]), m[0].settings.altitude_m) for m in moves])
        tas = np.where(fly, speed, 0.0)
        lat, lon = lonlat[:, 1], lonlat[:, 0]
        traf.lat[idx] = lat
        traf.lon[idx] = lon
        traf.coslat[idx] = np.cos(np.radians(lat))
        _fill(idx, alt, traf.alt, traf.selalt)
        cas = aero.vtas2cas(tas, alt)
        _fill(idx, tas, traf.tas, traf.gs, traf.aptas, ap.tas, actwp.turnspd)
        _fill(idx, cas, traf.cas, traf.selspd)
        w = self.w
        wlat, wlon = w["lat"][row], w["lon"][row]
        qdr, dist_nm = geo.qdrdist(lat, lon, wlat, wlon)
        qdr = np.asarray(qdr, dtype=float) % 360.0
        # Re-injected aircraft were flying along their leg: start them on the leg's track (a bearing
        # to the waypoint would make those spawned beside and close to it swerve by tens of metres).
        _fill(idx, np.where(fly, w["leg_qdr"][row], qdr), traf.hdg, traf.trk, ap.trk)
        _fill(idx, qdr, ap.qdr2wp, actwp.curlegdir)
        ap.dist2wp[idx] = np.asarray(dist_nm) * aero.nm
        actwp.curleglen[idx] = ap.dist2wp[idx]
        routes = ap.route  # one look-up through BlueSky's entity proxy, not one per aircraft
        for i, kk in zip(idx.tolist(), k.tolist(), strict=True):
            routes[i].iactwp = kk
        actwp.lat[idx] = wlat
        actwp.lon[idx] = wlon
        actwp.flyby[idx] = 1.0
        actwp.xtoalt[idx] = w["xtoalt"][row]
        actwp.nextaltco[idx] = w["toalt"][row]
        actwp.torta[idx] = w["torta"][row]
        actwp.xtorta[idx] = w["xtorta"][row]
        nq = w["next_qdr"][row]
        actwp.next_qdr[idx] = nq
        actwp.swlastwp[idx] = k == nwp - 1
        # Fly-by turn distance with the default bank angle (Route.direct -> ActiveWaypoint.calcturn).
        bank = ap.bankdef[idx]
        turnrad = tas**2 / (aero.g0 * np.tan(bank))
        local_next = np.where(nq < -900.0, qdr, nq)
        dq = (local_next % 360.0 - qdr % 360.0 + 180.0) % 360.0 - 180.0
        actwp.turndist[idx] = np.abs(turnrad * np.tan(np.radians(0.5 * np.abs(dq))))
        actwp.turnrad[idx] = turnrad
        ap.turnphi[idx] = bank
        traf.swlnav[idx] = fly
        _fill(idx, 0.0, traf.vs, actwp.nextturnlat, actwp.nextturnlon)
        _fill(
            idx, False, actwp.flyturn, actwp.turnfromlastwp, actwp.turntonextwp, traf.swvnav, traf.swvnavspd
        )
        _fill(  # BlueSky's "none"
            idx,
            -999.0,
            ap.dist2vs,
            actwp.turnbank,
            actwp.turnhdgr,
            actwp.nextturnspd,
            actwp.nextturnrad,
            actwp.nextturnhdgr,
            actwp.nextturnidx,
            actwp.nextspd,
            actwp.spd,
            actwp.spdcon,
            actwp.oldturnspd,
        )


def _fill(idx: np.ndarray, value: Any, *arrays: np.ndarray) -> None:
    """``array[idx] = value`` for each of ``arrays`` (BlueSky's per-aircraft state arrays)."""
    for array in arrays:
        array[idx] = value


class Recorder:
    """Every job's samples of one run, buffered: :meth:`add` keeps each sample of every aircraft (one
    :meth:`Fleet.sample`) and :meth:`flush` cuts the buffered samples into each unfinished job's columns
    at once (per job and flush, not per job and sample: a run of 64 jobs samples 1 000+ times).
    Flush before any job's ``done`` changes and before reading a job's :meth:`columns`."""

    KEYS = ("lat", "lon", "alt", "act", "tas", "cohort")

    def __init__(self, n_jobs: int) -> None:
        self._blocks: list[dict[str, list[np.ndarray]]] = [{k: [] for k in self.KEYS} for _ in range(n_jobs)]
        self._t: list[list[float]] = [[] for _ in range(n_jobs)]
        self._chunk: list[list[int]] = [[] for _ in range(n_jobs)]
        self._buf: list[tuple[float, int, dict[str, np.ndarray]]] = []

    def add(self, t: float, chunk: int, sample: dict[str, np.ndarray]) -> None:
        """Keep the sample at sim time ``t`` (s) of chunk ``chunk``."""
        self._buf.append((t, chunk, sample))

    def flush(self, offsets: np.ndarray, done: Sequence[bool]) -> None:
        """Append the buffered samples to every job not ``done`` (aircraft ``offsets[j]:offsets[j + 1]``)."""
        if not self._buf:
            return
        stacked = {k: np.stack([s[k] for _, _, s in self._buf]) for k in self.KEYS}
        times = [t for t, _, _ in self._buf]
        chunks = [c for _, c, _ in self._buf]
        for j, finished in enumerate(done):
            if finished:
                continue
            sl = slice(int(offsets[j]), int(offsets[j + 1]))
            for k in self.KEYS:
                self._blocks[j][k].append(stacked[k][:, sl].copy())
            self._t[j] += times
            self._chunk[j] += chunks
        self._buf = []

    def columns(self, j: int) -> dict[str, np.ndarray]:
        """Job ``j``'s samples: ``t`` (T,) s, ``chunk`` (T,) and (T, n) columns of :data:`KEYS` (then
        forgotten here)."""
        out = {k: np.concatenate(self._blocks[j][k]) for k in self.KEYS}
        out["t"] = np.array(self._t[j], dtype=float)
        out["chunk"] = np.array(self._chunk[j], dtype=np.int64)
        self._blocks[j] = {k: [] for k in self.KEYS}
        self._t[j], self._chunk[j] = [], []
        return out
