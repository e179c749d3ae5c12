"""BlueSky in one process: the engine that flies Monte-Carlo jobs (used by :mod:`app.adapters.bluesky`).

BlueSky keeps its whole simulation in module-level singletons (``bs.traf``, ``bs.sim``) and takes
~5 s to initialise, so each worker *process* initialises it once (``bs.init(mode="sim",
detached=True)``, working directory in the cache directory, stdout silenced) and then serves any number
of runs, calling ``bs.sim.reset()`` between them. One run flies every job it is given at once (one
fleet of ``aircraft`` per job): BlueSky's cost per step is nearly independent of the number of aircraft.

Hot paths, measured (BlueSky 1.1, 2 cores): a step costs ~1.3-1.6 ms for 100-500 aircraft; routes
are built once per job on a template aircraft with ``Route.addwpt`` (~0.17 ms per waypoint) and
copied to the others; re-injected aircraft are teleported and re-targeted with a vectorised
equivalent of ``Route.direct`` (lat/lon waypoints, no altitude/speed constraints, fly-by turns),
instead of ~0.12 ms per aircraft per chunk; ``bs.sim.reset()`` skips the navigation-database reload
(0.4 s) because our runs leave it untouched; the performance model's 1-s periodic update is slowed to
60 s (identical traces, ~20 % less CPU) and the unused trail and conditional-command updates are
switched off (identical traces).

Jobs with ``reinjection="none"`` fly continuously (no teleport after take-off); with
``schedule_keeping_tau_s`` their speed commands are set every sample from their measured progress
(:func:`~app.domain.contracts.reinjection.schedule_speeds`).
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.adapters.fast_local import FastLocal
from app.domain.contracts.reinjection import initial_fleet, job_rng, reinject, schedule_speeds
from app.domain.contracts.simulation import (
    ARRIVED,
    DEFAULT_BANK_RAD,
    FleetState,
    MonteCarloSettings,
    SimulationJob,
    Traces,
)
from app.domain.geo import LocalFrame


class SimulatorError(RuntimeError):
    """The BlueSky worker failed or died."""


@dataclass
class Payload:
    """A job as sent to a worker (plain data: the frame is rebuilt there)."""

    waypoints_xy: np.ndarray
    lon0: float
    lat0: float
    settings: MonteCarloSettings
    cruise_speed_mps: float

    @classmethod
    def of(cls, job: SimulationJob) -> Payload:
        return cls(job.waypoints_xy, job.frame.lon0, job.frame.lat0, job.settings, job.cruise_speed_mps)


def _no_op() -> None:
    return None


def _no_op_any(*_args: Any, **_kwargs: Any) -> None:
    return None


class Engine:
    """BlueSky, initialised once in this process. Not thread-safe; one per process."""

    def __init__(self, workdir: Path) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        with contextlib.redirect_stdout(io.StringIO()):
            import bluesky as bs

            bs.init(mode="sim", detached=True, workdir=str(workdir))
            from bluesky.core import simtime
            from bluesky.tools import aero, geo
            from bluesky.traffic.route import Route
        # Our runs never modify the navigation database (only lat/lon waypoints), so the reset that
        # bs.sim.reset() triggers, a 0.4-s reload of the nav pickles, is skipped.
        bs.navdb.reset = _no_op
        self.bs = bs
        self.geo = geo
        self.aero = aero
        self.Route = Route
        self.simtime = simtime
        self._frames: dict[tuple[float, float], LocalFrame] = {}
        self._fast: dict[tuple[float, float], FastLocal] = {}
        self._cohort = np.zeros(0, dtype=np.int64)

    def frame(self, lon0: float, lat0: float) -> LocalFrame:
        key = (lon0, lat0)
        if key not in self._frames:
            self._frames[key] = LocalFrame(lon0, lat0)
        return self._frames[key]

    # -- runs --

    def simulate(self, payloads: Sequence[Payload], on_done: Any = None) -> list[Traces]:
        """Fly the payloads; ``on_done(i, traces)`` is called as soon as job ``i`` has finished."""
        jobs = [
            SimulationJob(
                p.waypoints_xy, self._lonlat(p), self.frame(p.lon0, p.lat0), p.settings, p.cruise_speed_mps
            )
            for p in payloads
        ]
        # Jobs share one run only if they share the global sim parameters (step, sampling, wind).
        out: list[Traces | None] = [None] * len(jobs)
        groups: dict[Any, list[int]] = {}
        for i, j in enumerate(jobs):
            s = j.settings
            groups.setdefault((s.simdt_s, s.sample_s, s.chunk_s, s.wind, s.turbulence), []).append(i)
        for idx in groups.values():

            def done_cb(k: int, tr: Traces, idx: list[int] = idx) -> None:
                out[idx[k]] = tr
                if on_done is not None:
                    on_done(idx[k], tr)

            self._run([jobs[i] for i in idx], done_cb)
        return [t for t in out if t is not None]

    def fast(self, frame: LocalFrame) -> FastLocal:
        key = (frame.lon0, frame.lat0)
        if key not in self._fast:
            self._fast[key] = FastLocal(frame)
        return self._fast[key]

    def _lonlat(self, p: Payload) -> np.ndarray:
        lon, lat = self.frame(p.lon0, p.lat0).to_wgs84(p.waypoints_xy[:, 0], p.waypoints_xy[:, 1])
        return np.column_stack([lon, lat])

    def _run(self, jobs: list[SimulationJob], done_cb: Any) -> None:
        bs = self.bs
        s0 = jobs[0].settings
        bs.settings.simdt = s0.simdt_s
        with contextlib.redirect_stdout(io.StringIO()):
            bs.sim.reset()
            self.simtime.setdt(s0.simdt_s)
        # Per-step work our runs never use: display trails and conditional stack commands (set after
        # every reset, which may rebuild these objects). Identical traces.
        for part in (bs.traf.trails, bs.traf.cond):
            part.update = _no_op_any
        bs.sim.simdt = s0.simdt_s
        bs.sim.setseed(int(s0.seed) % (2**32))
        if s0.wind is not None:
            # One wind point = a uniform field (direction it blows from, degrees; speed m/s).
            lon, lat = jobs[0].waypoints_lonlat[0]
            bs.traf.wind.addpoint(float(lat), float(lon), float(s0.wind.from_deg), float(s0.wind.speed_mps))
        if s0.turbulence:
            bs.traf.setnoise(True)

        sizes = [j.settings.aircraft for j in jobs]
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        ntot = int(offsets[-1])
        ids = [f"J{j}A{i}" for j, n in enumerate(sizes) for i in range(n)]
        lat0 = np.concatenate(
            [np.full(n, j.waypoints_lonlat[0, 1]) for j, n in zip(jobs, sizes, strict=True)]
        )
        lon0 = np.concatenate(
            [np.full(n, j.waypoints_lonlat[0, 0]) for j, n in zip(jobs, sizes, strict=True)]
        )
        alts = np.concatenate([np.full(n, j.settings.altitude_m) for j, n in zip(jobs, sizes, strict=True)])
        types = [j.settings.aircraft_type for j, n in zip(jobs, sizes, strict=True) for _ in range(n)]
        with contextlib.redirect_stdout(io.StringIO()):
            bs.traf.cre(ids, types, lat0, lon0, np.zeros(ntot), alts, np.full(ntot, 15.0))
        unknown = {t for t in types if t.upper() not in self._rotor_types()}
        if unknown:
            raise SimulatorError(f"unknown aircraft type(s) for BlueSky OpenAP: {sorted(unknown)}")
        bs.traf.swvnav[:] = False
        bs.traf.swvnavspd[:] = False
        for j, job in enumerate(jobs):  # turns no wider than the job's turn_radius_m (when set)
            if job.settings.turn_radius_m is not None:
                bs.traf.ap.bankdef[offsets[j] : offsets[j + 1]] = job.bank_rad(DEFAULT_BANK_RAD)

        rngs = [job_rng(j.settings) for j in jobs]
        legs = []
        for j, job in enumerate(jobs):
            legs.append(self._build_routes(job, int(offsets[j]), sizes[j]))
        states = [initial_fleet(job, rng) for job, rng in zip(jobs, rngs, strict=True)]
        self._cohort = np.ones(ntot, dtype=np.int64)
        for j, job in enumerate(jobs):
            self._apply(job, legs[j], np.arange(offsets[j], offsets[j + 1]), states[j])
        with contextlib.redirect_stdout(io.StringIO()):
            bs.sim.op()
            # The performance model's periodic update (flight phase, speed envelope, drag, fuel flow;
            # every 1 s by default) does not change these cruise-only rotorcraft kinematics: measured,
            # the traces are identical bit for bit with it every 60 s, and a run costs ~20 % less.
            self.simtime.setdt(60.0, target="performance")

        steps_per_sample = round(s0.sample_s / s0.simdt_s)
        samples_per_chunk = round(s0.chunk_s / s0.sample_s)
        limits = [j.duration_limit_s() for j in jobs]
        done = [False] * len(jobs)
        rec: list[dict[str, list[Any]]] = [  # per job: sample time (s) and per-aircraft columns
            {"t": [], "lat": [], "lon": [], "alt": [], "act": [], "tas": [], "chunk": [], "cohort": []}
            for _ in jobs
        ]
        arrived = np.zeros(ntot, dtype=bool)
        routes = bs.traf.ap.route
        # The t = 0 sample: the initial fleet.
        self._legs = legs
        self._record(jobs, rec, offsets, done, 0.0, arrived, routes, 0)
        own_speed = [st.speed.copy() for st in states]  # each aircraft's own (drawn) speed, m/s
        keepers = [j for j, job in enumerate(jobs) if job.settings.schedule_keeping_tau_s is not None]
        t = 0.0
        chunk = 0
        while not all(done):
            for k in range(samples_per_chunk):
                for _ in range(steps_per_sample):
                    bs.sim.step()
                t = round((chunk * samples_per_chunk + k + 1) * s0.sample_s, 9)
                if abs(bs.sim.simt - t) > 1e-6:
                    raise SimulatorError(f"BlueSky clock at {bs.sim.simt} s, expected {t} s")
                arrived |= ~bs.traf.swlnav
                self._record(jobs, rec, offsets, done, t, arrived, routes, chunk)
                for j in keepers:
                    if not done[j]:
                        self._keep_schedule(
                            jobs[j], rec[j], own_speed[j], np.arange(offsets[j], offsets[j + 1]), t
                        )
                # A job ends with the sample at which its last aircraft passed the last waypoint.
                for j in range(len(jobs)):
                    if not done[j] and arrived[offsets[j] : offsets[j + 1]].all():
                        done[j] = True
                        done_cb(j, self._traces(jobs[j], rec[j]))
                if all(done):
                    break
            for j, job in enumerate(jobs):
                if done[j]:
                    continue
                sl = slice(offsets[j], offsets[j + 1])
                if arrived[sl].all() or t >= limits[j]:
                    done[j] = True
                    done_cb(j, self._traces(job, rec[j]))
                    continue
                if job.settings.reinjection == "none":  # continuous flight: no re-injection, no teleport
                    continue
                last = rec[j]
                xy = np.column_stack(self.fast(job.frame).to_local(last["lon"][-1], last["lat"][-1]))
                state = FleetState(xy, last["act"][-1].copy(), own_speed[j])
                new = reinject(job, state, rngs[j], time_s=t)
                own_speed[j] = new.speed.copy()
                idx = np.arange(offsets[j], offsets[j + 1])
                arrived[sl] = new.active == ARRIVED
                self._cohort[sl] = new.active
                self._apply(job, legs[j], idx, new)
            # The aircraft of jobs that finished leave the run: a step costs in proportion to the
            # aircraft flying, and the others' state is their own (identical traces).
            gone = [j for j in range(len(jobs)) if done[j] and sizes[j] > 0]
            if gone and not all(done):
                drop = np.concatenate([np.arange(offsets[j], offsets[j + 1]) for j in gone])
                bs.traf.delete(drop.tolist())
                arrived = np.delete(arrived, drop)
                self._cohort = np.delete(self._cohort, drop)
                sizes = [0 if j in gone else n for j, n in enumerate(sizes)]
                offsets = np.concatenate([[0], np.cumsum(sizes)])
                routes = bs.traf.ap.route
            chunk += 1

    def _keep_schedule(
        self, job: SimulationJob, last: dict[str, list], speed: np.ndarray, idx: np.ndarray, t: float
    ) -> None:
        """Schedule keeping of a continuous fleet: new speed commands from the sample just recorded."""
        act = last["act"][-1]
        fly = act != ARRIVED
        if not fly.any():
            return
        xy = np.column_stack(self.fast(job.frame).to_local(last["lon"][-1], last["lat"][-1]))
        cmd = schedule_speeds(job, FleetState(xy[fly], act[fly], speed[fly]), t)
        i = idx[fly]
        self.bs.traf.selspd[i] = self.aero.vtas2cas(cmd, self.bs.traf.alt[i])

    def _rotor_types(self) -> set[str]:
        coeff = self.bs.traf.perf.coeff
        return {k.upper() for k in coeff.actypes_rotor} | {
            k.upper() for k in getattr(coeff, "actypes_fixwing", [])
        }

    def _active(self, j: int, sl: slice, routes: list) -> np.ndarray:
        """Route index + 1 (= waypoint index) of each aircraft's active waypoint, vectorised.

        The active waypoint's lat/lon in ``actwp`` are copies of the route's, so matching them finds
        ``iactwp`` without a Python loop over the aircraft; the loop remains the fallback.
        """
        wl, wo = self._legs[j]["lat"], self._legs[j]["lon"]
        eq = (self.bs.traf.actwp.lat[sl, None] == wl[None, :]) & (
            self.bs.traf.actwp.lon[sl, None] == wo[None, :]
        )
        if eq.any(axis=1).all():
            return np.argmax(eq, axis=1).astype(np.int64) + 1
        return np.fromiter((r.iactwp for r in routes[sl]), dtype=np.int64) + 1

    def _record(
        self,
        jobs: list[SimulationJob],
        rec: list[dict[str, list[Any]]],
        offsets: np.ndarray,
        done: list[bool],
        t: float,
        arrived: np.ndarray,
        routes: list,
        chunk: int,
    ) -> None:
        """Append the sample at sim time ``t`` (s) of every unfinished job to its columns in ``rec``."""
        bs = self.bs
        for j, job in enumerate(jobs):
            if done[j]:
                continue
            sl = slice(offsets[j], offsets[j + 1])
            act = np.full(sl.stop - sl.start, ARRIVED, dtype=np.int64)
            fly = ~arrived[sl]
            act[fly] = self._active(j, sl, routes)[fly]
            lat = bs.traf.lat[sl].copy()
            lon = bs.traf.lon[sl].copy()
            a = act
            parked = a == ARRIVED
            lon[parked], lat[parked] = job.waypoints_lonlat[-1]
            r = rec[j]
            r["t"].append(t)
            r["lat"].append(lat)
            r["lon"].append(lon)
            r["alt"].append(bs.traf.alt[sl].copy())
            r["act"].append(a)
            r["tas"].append(np.where(parked, 0.0, bs.traf.tas[sl]))
            r["chunk"].append(chunk)
            r["cohort"].append(self._cohort[sl].copy())

    def _traces(self, job: SimulationJob, r: dict[str, list]) -> Traces:
        lat = np.array(r["lat"])
        lon = np.array(r["lon"])
        x, y = self.fast(job.frame).to_local(lon.ravel(), lat.ravel())
        return Traces(
            t=np.array(r["t"], dtype=float),
            x=np.asarray(x).reshape(lat.shape),
            y=np.asarray(y).reshape(lat.shape),
            alt=np.array(r["alt"]),
            active=np.array(r["act"], dtype=np.int64),
            tas=np.array(r["tas"]),
            chunk=np.array(r["chunk"], dtype=np.int64),
            cohort=np.array(r["cohort"], dtype=np.int64),
        )

    # -- routes and teleporting --

    def _build_routes(self, job: SimulationJob, first: int, n: int) -> dict[str, np.ndarray]:
        """Route waypoints 1..n-1 of the job on every aircraft; returns per-leg guidance data."""
        Route = self.Route
        routes = self.bs.traf.ap.route
        tmpl = routes[first]
        name = self.bs.traf.id[first]
        for lon, lat in job.waypoints_lonlat[1:]:
            tmpl.addwpt(first, name, Route.wplatlon, float(lat), float(lon), -999.0, -999.0)
        skip = {"acid"}
        for i in range(first + 1, first + n):
            r = routes[i]
            for key, val in vars(tmpl).items():
                if key in skip:
                    continue
                setattr(r, key, list(val) if isinstance(val, list) else val)
        wlat = np.asarray(tmpl.wplat, dtype=float)
        wlon = np.asarray(tmpl.wplon, dtype=float)
        nwp = len(wlat)
        next_qdr = np.full(nwp, -999.0)
        if nwp > 1:
            q, _ = self.geo.qdrdist(wlat[:-1], wlon[:-1], wlat[1:], wlon[1:])
            next_qdr[:-1] = q
        all_lon, all_lat = job.waypoints_lonlat[:, 0], job.waypoints_lonlat[:, 1]
        leg_qdr, _ = self.geo.qdrdist(all_lat[:-1], all_lon[:-1], all_lat[1:], all_lon[1:])
        return {
            "leg_qdr": np.asarray(leg_qdr, dtype=float) % 360.0,
            "lat": wlat,
            "lon": wlon,
            "next_qdr": next_qdr,
            "xtoalt": np.asarray(tmpl.wpxtoalt, dtype=float),
            "toalt": np.asarray(tmpl.wptoalt, dtype=float),
            "torta": np.asarray(tmpl.wptorta, dtype=float),
            "xtorta": np.asarray(tmpl.wpxtorta, dtype=float),
        }

    def _apply(
        self, job: SimulationJob, legs: dict[str, np.ndarray], idx: np.ndarray, st: FleetState
    ) -> None:
        """Teleport aircraft ``idx`` to ``st`` and point each at its active waypoint (vectorised DIRECT)."""
        bs, geo, aero = self.bs, self.geo, self.aero
        traf, actwp, ap = bs.traf, bs.traf.actwp, bs.traf.ap
        lonlat = job.to_lonlat(st.xy)
        fly = st.active != ARRIVED
        k = np.where(fly, st.active - 1, len(legs["lat"]) - 1)  # route index (route holds wp 1..n-1)
        alt = np.full(len(idx), job.settings.altitude_m)
        tas = np.where(fly, st.speed, 0.0)
        lat, lon = lonlat[:, 1], lonlat[:, 0]
        traf.lat[idx] = lat
        traf.lon[idx] = lon
        traf.coslat[idx] = np.cos(np.radians(lat))
        _fill(idx, alt, traf.alt, traf.selalt)
        cas = aero.vtas2cas(tas, alt)
        _fill(idx, tas, traf.tas, traf.gs, traf.aptas, ap.tas, actwp.turnspd)
        _fill(idx, cas, traf.cas, traf.selspd)
        wlat, wlon = legs["lat"][k], legs["lon"][k]
        qdr, dist_nm = geo.qdrdist(lat, lon, wlat, wlon)
        qdr = np.asarray(qdr, dtype=float) % 360.0
        # Re-injected aircraft were flying along their leg: start them on the leg's track (a bearing
        # to the waypoint would make those spawned beside and close to it swerve by tens of metres).
        _fill(idx, np.where(fly, legs["leg_qdr"][k], qdr), traf.hdg, traf.trk, ap.trk)
        _fill(idx, qdr, ap.qdr2wp, actwp.curlegdir)
        ap.dist2wp[idx] = np.asarray(dist_nm) * aero.nm
        actwp.curleglen[idx] = ap.dist2wp[idx]
        for i, kk in zip(idx.tolist(), k.tolist(), strict=True):
            ap.route[i].iactwp = kk
        actwp.lat[idx] = wlat
        actwp.lon[idx] = wlon
        actwp.flyby[idx] = 1.0
        actwp.xtoalt[idx] = legs["xtoalt"][k]
        actwp.nextaltco[idx] = legs["toalt"][k]
        actwp.torta[idx] = legs["torta"][k]
        actwp.xtorta[idx] = legs["xtorta"][k]
        nq = legs["next_qdr"][k]
        actwp.next_qdr[idx] = nq
        actwp.swlastwp[idx] = k == len(legs["lat"]) - 1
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
