"""BlueSky in one process: the engine that flies Monte-Carlo jobs (used by :mod:`app.adapters.bluesky`).

BlueSky keeps its whole simulation in module-level singletons (``bs.traf``, ``bs.sim``) and takes
~5 s to initialise, so each worker *process* initialises it once (``bs.init(mode="sim",
detached=True)``, working directory in the cache directory, stdout silenced) and then serves any number
of runs, calling ``bs.sim.reset()`` between them. One run flies every job it is given at once (one
fleet of ``aircraft`` per job). A step has a fixed cost (~1 ms) and a cost per aircraft (~1.5 us at
1 000-6 000 aircraft, metro routes, 2 cores): a run of 8 contracts costs ~0.45 s of CPU per contract,
one of 32 ~0.3 s, so bigger runs pay, up to the per-aircraft floor.

Hot paths, measured (BlueSky 1.1.1): routes are built once per job on a template aircraft with
``Route.addwpt`` (~0.17 ms per waypoint) and copied to the others; every sample reads BlueSky's
arrays once for all the jobs of the run and every chunk boundary teleports and re-targets the
re-injected aircraft of all of them in one vectorised equivalent of ``Route.direct`` (lat/lon
waypoints, no altitude/speed constraints, fly-by turns): :class:`~app.adapters.bluesky_fleet.Fleet`
(per job, these cost ~0.1 s of CPU per contract in runs of 32: a third of the run);
``bs.sim.reset()`` skips the navigation-database reload (0.4 s) because our runs leave it untouched;
the performance model's 1-s periodic update is slowed to 60 s (identical traces, ~20 % less CPU) and
the unused trail and conditional-command updates are switched off (identical traces).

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

from app.adapters import bluesky_kinematics, bluesky_lean
from app.adapters.bluesky_fleet import Fleet, Recorder, build_routes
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
        # The atmosphere and airspeed conversions, computed again only when their altitude and speed
        # arrays change (identical values; app.adapters.bluesky_lean).
        bluesky_lean.install_atmosphere()
        self.bs = bs
        self.geo = geo
        self.aero = aero
        self.Route = Route
        self.simtime = simtime
        self._frames: dict[tuple[float, float], LocalFrame] = {}
        self._fast: dict[tuple[float, float], FastLocal] = {}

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
        # The same autopilot and performance limits with the work our fleets mask away skipped
        # (identical traces; app.adapters.bluesky_lean).
        bluesky_lean.install(bs)
        bluesky_kinematics.install(bs)  # level flight's vertical work skipped (identical traces)
        # ADS-B reports (copies of 8 state arrays every step) are read only by conflict detection, which
        # is BlueSky's base class here (no detection, no resolution): skipped, identical traces. The
        # ADS-B model is a replaceable entity: its proxy holds the method that traf.update() calls.
        if bs.traf.cd._selected().__name__ == "ConflictDetection" and not bs.traf.adsb.transnoise:
            bs.traf.adsb.__dict__["update"] = _no_op_any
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
        known = self._rotor_types()
        unknown = {t for t in types if t.upper() not in known}
        if unknown:
            raise SimulatorError(f"unknown aircraft type(s) for BlueSky OpenAP: {sorted(unknown)}")
        bs.traf.swvnav[:] = False
        bs.traf.swvnavspd[:] = False
        for j, job in enumerate(jobs):  # turns no wider than the job's turn_radius_m (when set)
            if job.settings.turn_radius_m is not None:
                bs.traf.ap.bankdef[offsets[j] : offsets[j + 1]] = job.bank_rad(DEFAULT_BANK_RAD)

        rngs = [job_rng(j.settings) for j in jobs]
        legs = [build_routes(self, job, int(offsets[j]), sizes[j]) for j, job in enumerate(jobs)]
        fleet = Fleet(jobs, legs, sizes)
        bluesky_lean.use_fleet(bs, fleet)  # waypoint switching from the fleet's route tables
        states = [initial_fleet(job, rng) for job, rng in zip(jobs, rngs, strict=True)]
        fleet.teleport(
            self, [(job, j, np.arange(offsets[j], offsets[j + 1]), states[j]) for j, job in enumerate(jobs)]
        )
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
        rec = Recorder(len(jobs))
        arrived = np.zeros(ntot, dtype=bool)
        # The t = 0 sample: the initial fleet.
        last = fleet.sample(bs.traf, arrived, offsets)
        rec.add(0.0, 0, last)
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
                last = fleet.sample(bs.traf, arrived, offsets)
                rec.add(t, chunk, last)
                for j in keepers:
                    if not done[j]:
                        sl = slice(offsets[j], offsets[j + 1])
                        self._keep_schedule(jobs[j], last, sl, own_speed[j], t)
                # A job ends with the sample at which its last aircraft passed the last waypoint.
                landed = np.concatenate([[0], np.cumsum(arrived)])
                ended = [
                    j
                    for j in range(len(jobs))
                    if not done[j] and landed[offsets[j + 1]] - landed[offsets[j]] == sizes[j]
                ]
                if ended:
                    rec.flush(offsets, done)
                for j in ended:
                    done[j] = True
                    done_cb(j, self._traces(jobs[j], rec.columns(j)))
                if all(done):
                    break
            rec.flush(offsets, done)
            moves = []
            xy_all: dict[int, np.ndarray] = {}  # frame -> every aircraft's last sampled position, metres
            for j, job in enumerate(jobs):
                if done[j]:
                    continue
                sl = slice(offsets[j], offsets[j + 1])
                if arrived[sl].all() or t >= limits[j]:
                    done[j] = True
                    done_cb(j, self._traces(job, rec.columns(j)))
                    continue
                if job.settings.reinjection == "none":  # continuous flight: no re-injection, no teleport
                    continue
                if id(job.frame) not in xy_all:
                    xy_all[id(job.frame)] = np.column_stack(
                        self.fast(job.frame).to_local(last["lon"], last["lat"])
                    )
                state = FleetState(xy_all[id(job.frame)][sl], last["act"][sl].copy(), own_speed[j])
                new = reinject(job, state, rngs[j], time_s=t)
                own_speed[j] = new.speed.copy()
                arrived[sl] = new.active == ARRIVED
                fleet.cohort[sl] = new.active
                moves.append((job, j, np.arange(offsets[j], offsets[j + 1]), new))
            fleet.teleport(self, moves)
            # The aircraft of jobs that finished leave the run: a step costs in proportion to the
            # aircraft flying, and the others' state is their own (identical traces).
            gone = [j for j in range(len(jobs)) if done[j] and sizes[j] > 0]
            if gone and not all(done):
                drop = np.concatenate([np.arange(offsets[j], offsets[j + 1]) for j in gone])
                bs.traf.delete(drop.tolist())
                arrived = np.delete(arrived, drop)
                fleet.drop(drop)
                sizes = [0 if j in gone else n for j, n in enumerate(sizes)]
                offsets = np.concatenate([[0], np.cumsum(sizes)])
            chunk += 1

    def _keep_schedule(
        self, job: SimulationJob, last: dict[str, np.ndarray], sl: slice, speed: np.ndarray, t: float
    ) -> None:
        """Schedule keeping of a continuous fleet (aircraft ``sl``): new speed commands from the sample
        just taken (:meth:`Fleet.sample`)."""
        act = last["act"][sl]
        fly = act != ARRIVED
        if not fly.any():
            return
        xy = np.column_stack(self.fast(job.frame).to_local(last["lon"][sl], last["lat"][sl]))
        cmd = schedule_speeds(job, FleetState(xy[fly], act[fly], speed[fly]), t)
        i = np.arange(sl.start, sl.stop)[fly]
        self.bs.traf.selspd[i] = self.aero.vtas2cas(cmd, self.bs.traf.alt[i])

    def _rotor_types(self) -> set[str]:
        coeff = self.bs.traf.perf.coeff
        return {k.upper() for k in coeff.actypes_rotor} | {
            k.upper() for k in getattr(coeff, "actypes_fixwing", [])
        }

    def _traces(self, job: SimulationJob, r: dict[str, np.ndarray]) -> Traces:
        lat = r["lat"]
        lon = r["lon"]
        x, y = self.fast(job.frame).to_local(lon.ravel(), lat.ravel())
        return Traces(
            t=np.array(r["t"], dtype=float),
            x=np.asarray(x).reshape(lat.shape),
            y=np.asarray(y).reshape(lat.shape),
            alt=r["alt"],
            active=r["act"],
            tas=r["tas"],
            chunk=r["chunk"],
            cohort=r["cohort"],
        )
