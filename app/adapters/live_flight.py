"""Live flights in BlueSky: accepted operations flown step by step, one aircraft each, for telemetry.

The flying client (``python -m app fly``) asks :class:`LiveFlight` to advance the simulation to a time
and gets the 1-Hz position reports flown up to it, so it can post them in real time or scaled time.
BlueSky runs headless in a spawned process (initialised once, stdout silenced), as in
:mod:`app.verification.fleet`, whose along-route projection and equal-area plane
(:mod:`app.verification.plane`) are reused here.

The fleet model (:func:`live_fleet`: the verification fleet's
:class:`app.verification.flights.FlightModel` with its uniform spread), per aircraft:

* take-off at the operation's departure, uniformly in a disc of ``initial_radius_m`` (30 m) around
  the origin;
* its own speed error, uniform in ``+- speed_spread_mps`` (1 m/s) around the cruise speed;
* schedule keeping every ``speed_redraw_s`` (1 s): the speed command is cruise + its error + the
  along-track error (true position projected on the route, against cruise x time since departure) over
  ``schedule_tau_s``, within ``+- schedule_max_mps``;
* LNAV along the route's waypoints at the operation's mid-band altitude, ``simdt_s`` = 0.25 s steps,
  turning no wider than the contract's stated ``turn_radius_m`` (BlueSky's 25-deg bank when none);
* on the pad: ``pad_s`` seconds before its departure it reports, once a second like in flight, its
  take-off point (at its flight altitude: the model has no climb) with ground speed 0.

Deviations (:class:`Deviation`) are injected on chosen aircraft ``start_s`` after departure for
``duration_s`` (None: to the end): ``lateral`` steers off the route in heading mode until ``metres``
of cross-track offset and holds it parallel, then flies back to the route (LNAV, direct to the next
waypoint ahead); ``speed`` flies cruise + ``metres`` m/s (a speed fault) without schedule keeping.
Units: POSIX seconds, WGS84 lon/lat degrees, metres W84, m/s, degrees clockwise from north.
"""

from __future__ import annotations

import contextlib
import io
import math
import multiprocessing as mp
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.verification.fleet import bank_rad
from app.verification.model import FlightModel
from app.verification.plane import Plane, progress_m


class LiveFlightError(RuntimeError):
    """The BlueSky process failed or died."""


def live_fleet(seed: int = 0) -> FlightModel:
    """How the live fleet flies: the verification fleet's model (one description of an independent
    fleet), with the Monte-Carlo's uniform spread and schedule keeping every second over 10 s."""
    return FlightModel(spread="uniform", schedule_tau_s=10.0, speed_redraw_s=1.0, seed=seed)


@dataclass(frozen=True)
class Deviation:
    """An injected fault: ``kind`` "lateral" (``metres`` cross-track) or "speed" (cruise + ``metres`` m/s)."""

    kind: str
    start_s: float
    metres: float
    duration_s: float | None = None
    side: int = 1  # lateral: +1 right of track, -1 left

    def __post_init__(self) -> None:
        if self.kind not in ("lateral", "speed"):
            raise ValueError("deviation kind must be 'lateral' or 'speed'")
        if self.start_s < 0 or (self.duration_s is not None and self.duration_s <= 0):
            raise ValueError("deviation start_s >= 0 and duration_s > 0")


@dataclass(frozen=True)
class LiveAircraft:
    """One operation to fly: its id, route (WGS84 [[lon, lat], ...]), departure, cruise and altitude."""

    key: str
    waypoints: list[list[float]]
    departure: float
    cruise_mps: float
    altitude_m: float
    initial_radius_m: float | None = None  # the take-off disc (default: the fleet model's)
    turn_radius_m: float | None = None  # the contract's stated turns (None: BlueSky's 25-deg bank)


@dataclass(frozen=True)
class Sample:
    """One position report as flown."""

    key: str
    time: float
    lon: float
    lat: float
    altitude_m: float
    ground_speed_mps: float
    track_deg: float


@dataclass
class Advance:
    """What one :meth:`LiveFlight.advance` flew: samples (time order) and the keys that arrived."""

    samples: list[Sample] = field(default_factory=list)
    arrived: list[str] = field(default_factory=list)
    sim_time: float = 0.0
    done: bool = False


class LiveFlight:
    """A BlueSky process flying ``aircraft``; :meth:`advance` runs it to a POSIX time."""

    def __init__(
        self,
        aircraft: Sequence[LiveAircraft],
        model: FlightModel | None = None,
        deviations: Mapping[str, Deviation] | None = None,
        workdir: Path | None = None,
        pad_s: float = 0.0,
    ) -> None:
        if not aircraft:
            raise ValueError("nothing to fly")
        self.model = model or live_fleet()
        if self.model.spread != "uniform" or self.model.schedule_tau_s is None:
            raise ValueError("the live fleet flies the uniform spread with schedule keeping")
        self.aircraft = list(aircraft)
        self.deviations = dict(deviations or {})
        if pad_s < 0:
            raise ValueError("pad_s must be >= 0")
        self.pad_s = float(pad_s)
        # the simulated clock starts when the first aircraft is on its pad
        self.t0 = float(math.floor(min(a.departure for a in self.aircraft) - self.pad_s))
        self.workdir = workdir or Path(
            os.environ.get("UAM_CACHE_DIR", Path.home() / ".cache" / "uam-bluesky")
        )
        self._proc: Any = None
        self._conn: Any = None

    def start(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        plan = {
            "t0": self.t0,
            "pad_s": self.pad_s,
            "model": asdict(self.model),
            "aircraft": [asdict(a) for a in self.aircraft],
            "deviations": {k: asdict(d) for k, d in self.deviations.items()},
        }
        self._proc = ctx.Process(target=_worker, args=(child, plan, str(self.workdir)), daemon=True)
        self._proc.start()
        self._recv()  # ready

    def advance(self, until: float) -> Advance:
        """Fly up to POSIX time ``until``; returns the whole-second samples flown since the last call."""
        self._conn.send(("advance", float(until) - self.t0))
        out = self._recv()
        samples = [
            Sample(self.aircraft[j].key, self.t0 + t, lon, lat, alt, gs, trk)
            for j, t, lon, lat, alt, gs, trk in out["samples"]
        ]
        return Advance(
            samples, [self.aircraft[j].key for j in out["arrived"]], self.t0 + out["t"], bool(out["done"])
        )

    def _recv(self) -> Any:
        try:
            status, out = self._conn.recv()
        except EOFError:
            raise LiveFlightError(f"the BlueSky process died (exit code {self._proc.exitcode})") from None
        if status != "ok":
            raise LiveFlightError(f"BlueSky flight failed: {out}")
        return out

    def close(self) -> None:
        if self._proc is None:
            return
        with contextlib.suppress(Exception):
            self._conn.send(("stop", None))
        self._proc.join(timeout=5)
        if self._proc.is_alive():
            self._proc.kill()
        self._proc = None

    def __enter__(self) -> LiveFlight:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- in the BlueSky process -------------------------------------------------------------------------


def _worker(conn: Any, plan: dict[str, Any], workdir: str) -> None:
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - for the life of this process
    try:
        sim = _Sim(plan, workdir)
        conn.send(("ok", None))
        while True:
            cmd, arg = conn.recv()
            if cmd == "stop":
                return
            conn.send(("ok", sim.advance(float(arg))))
    except EOFError:
        return
    except Exception as exc:  # reported to the parent
        import traceback

        conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))


class _Sim:
    """One BlueSky run, advanced on demand (times relative to ``t0``, seconds)."""

    def __init__(self, plan: dict[str, Any], workdir: str) -> None:
        with contextlib.redirect_stdout(io.StringIO()):
            import bluesky as bs

            bs.init(mode="sim", detached=True, workdir=workdir)
            from bluesky.core import simtime

            m = plan["model"]
            bs.settings.simdt = m["simdt_s"]
            bs.sim.reset()
            simtime.setdt(m["simdt_s"])
            bs.sim.simdt = m["simdt_s"]
            bs.sim.op()
        self.bs = bs
        self.m = m
        self.simdt = float(m["simdt_s"])
        rng = np.random.default_rng(m["seed"])
        self.fleet = []
        t0 = plan["t0"]
        pad_s = float(plan.get("pad_s", 0.0))
        for j, a in enumerate(plan["aircraft"]):
            wp = np.asarray(a["waypoints"], dtype=float)
            plane = Plane(float(wp[0, 0]), float(wp[0, 1]))
            rx, ry = plane.xy(wp[:, 0], wp[:, 1])
            radius = a["initial_radius_m"] if a.get("initial_radius_m") is not None else m["initial_radius_m"]
            r = radius * math.sqrt(rng.uniform())
            ang = rng.uniform(0.0, 2 * math.pi)
            depart_s = math.ceil((a["departure"] - t0) / self.simdt - 1e-9) * self.simdt
            coslat = math.cos(math.radians(wp[0, 1]))
            lon = wp[0, 0] + r * math.cos(ang) / (111_320.0 * coslat)
            lat = wp[0, 1] + r * math.sin(ang) / 111_320.0
            east, north = (wp[1, 0] - lon) * 111_320.0 * coslat, (wp[1, 1] - lat) * 111_320.0
            self.fleet.append(
                {
                    "j": j,
                    "acid": f"L{j}",
                    "a": a,
                    "dep_rel": a["departure"] - t0,
                    "depart_s": depart_s,
                    "pad_from_s": a["departure"] - t0 - pad_s,  # reports on its pad from then
                    "pad_track_deg": math.degrees(math.atan2(east, north)) % 360.0,
                    "lon": lon,
                    "lat": lat,
                    "bias": rng.uniform(-m["speed_spread_mps"], m["speed_spread_mps"]),
                    "plane": plane,
                    "route_xy": np.column_stack([rx, ry]),
                    "cum": np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(rx), np.diff(ry)))]),
                    "dev": plan["deviations"].get(a["key"]),
                    "deviating": False,
                    "state": "waiting",  # waiting, flying, arrived
                    "i": -1,
                }
            )
        self.step = 0
        self.keep_steps = max(1, round(m["speed_redraw_s"] / self.simdt))
        self.sample_steps = round(1.0 / self.simdt)

    def advance(self, until_rel: float) -> dict[str, Any]:
        bs = self.bs
        samples: list[tuple] = []
        arrived: list[int] = []
        last = max(f["depart_s"] for f in self.fleet) + self.m["max_flight_s"]
        while self.step * self.simdt <= until_rel + 1e-9:
            t = self.step * self.simdt
            for f in self.fleet:
                if f["state"] == "waiting" and f["depart_s"] <= t + 1e-9:
                    self._create(f)
            if self.step % self.sample_steps == 0:
                for f in self.fleet:
                    if f["state"] == "waiting" and t >= f["pad_from_s"] - 1e-9:
                        alt = f["a"]["altitude_m"]
                        samples.append((f["j"], t, f["lon"], f["lat"], alt, 0.0, f["pad_track_deg"]))
                    if f["state"] != "flying":
                        continue
                    i = f["i"]
                    if not bs.traf.swlnav[i] and not f["deviating"]:
                        f["state"] = "arrived"
                        arrived.append(f["j"])
                        self._delete(f)
                        continue
                    samples.append(
                        (
                            f["j"],
                            t,
                            float(bs.traf.lon[i]),
                            float(bs.traf.lat[i]),
                            float(bs.traf.alt[i]),
                            float(bs.traf.gs[i]),
                            float(bs.traf.trk[i]) % 360.0,
                        )
                    )
            if self.step % self.keep_steps == 0:
                for f in self.fleet:
                    if f["state"] == "flying":
                        self._control(f, t)
            with contextlib.redirect_stdout(io.StringIO()):
                bs.sim.step()
            self.step += 1
            if t > last:
                for f in self.fleet:
                    if f["state"] == "flying":
                        f["state"] = "arrived"
                        arrived.append(f["j"])
                break
        done = all(f["state"] == "arrived" for f in self.fleet)
        return {"samples": samples, "arrived": arrived, "t": self.step * self.simdt, "done": done}

    def _create(self, f: dict[str, Any]) -> None:
        bs = self.bs
        from bluesky.tools import aero, geo
        from bluesky.traffic.route import Route

        a = f["a"]
        acid = f["acid"]
        wlon, wlat = a["waypoints"][1]
        hdg, _ = geo.qdrdist(f["lat"], f["lon"], wlat, wlon)
        v = a["cruise_mps"] + f["bias"]
        with contextlib.redirect_stdout(io.StringIO()):
            bs.traf.cre(
                acid, self.m["aircraft_type"], f["lat"], f["lon"], float(hdg) % 360.0, a["altitude_m"], 15.0
            )
            i = bs.traf.id.index(acid)
            bs.traf.ap.bankdef[i] = bank_rad(v + self.m["schedule_max_mps"], a.get("turn_radius_m"))
            route = bs.traf.ap.route[i]
            for k, (x, y) in enumerate(a["waypoints"][1:]):
                route.addwpt(i, f"{acid}W{k}", Route.wplatlon, float(y), float(x), -999.0, -999.0)
            Route.direct(i, f"{acid}W0")
        cas = float(aero.vtas2cas(v, a["altitude_m"]))
        bs.traf.swlnav[i] = True
        bs.traf.swvnav[i] = False
        bs.traf.swvnavspd[i] = False
        bs.traf.selalt[i] = a["altitude_m"]
        bs.traf.selspd[i] = cas
        bs.traf.tas[i], bs.traf.cas[i], bs.traf.gs[i] = v, cas, v
        f["i"] = i
        f["state"] = "flying"

    def _delete(self, f: dict[str, Any]) -> None:
        bs = self.bs
        with contextlib.redirect_stdout(io.StringIO()):
            i = bs.traf.id.index(f["acid"])
            bs.traf.delete(i)
        for g in self.fleet:  # BlueSky compacts its arrays: re-read every live index
            if g["state"] == "flying":
                g["i"] = bs.traf.id.index(g["acid"])

    def _control(self, f: dict[str, Any], t: float) -> None:
        """Schedule keeping (speed) and the injected deviation (heading / speed), once a keep period."""
        bs = self.bs
        from bluesky.tools import aero
        from bluesky.traffic.route import Route

        a, i = f["a"], f["i"]
        since = t - f["dep_rel"]
        dev = f["dev"]
        active = (
            dev is not None
            and since >= dev["start_s"]
            and (dev["duration_s"] is None or since < dev["start_s"] + dev["duration_s"])
        )
        px, py = f["plane"].xy(bs.traf.lon[i], bs.traf.lat[i])
        route_xy = f["route_xy"]
        leg = int(bs.traf.ap.route[i].iactwp) if bs.traf.swlnav[i] else self._leg_at(f, float(px), float(py))
        s_m = progress_m(route_xy, leg, float(px), float(py))
        v = a["cruise_mps"] + f["bias"]
        if not (active and dev["kind"] == "speed"):
            behind = a["cruise_mps"] * since - s_m
            v += float(
                np.clip(
                    behind / self.m["schedule_tau_s"], -self.m["schedule_max_mps"], self.m["schedule_max_mps"]
                )
            )
        else:
            v = a["cruise_mps"] + dev["metres"]
        bs.traf.selspd[i] = float(aero.vtas2cas(max(v, 0.5), bs.traf.alt[i]))
        if active and dev["kind"] == "lateral":
            f["deviating"] = True
            k = self._leg_at(f, float(px), float(py))
            d = route_xy[k + 1] - route_xy[k]
            hdg = math.degrees(math.atan2(d[0], d[1]))  # clockwise from north
            u = d / (np.hypot(*d) or 1.0)
            rel = np.array([float(px), float(py)]) - route_xy[k]
            cross = float(rel[0] * u[1] - rel[1] * u[0])  # > 0: right of track
            err = dev["metres"] - dev["side"] * cross
            turn = float(np.clip(1.5 * err, -45.0, 45.0)) * dev["side"]
            bs.traf.ap.selhdgcmd(i, (hdg + turn) % 360.0)
        elif f["deviating"]:  # back to the route: direct to the first waypoint well ahead
            f["deviating"] = False
            ahead = int(np.searchsorted(f["cum"], s_m + 60.0))
            ahead = min(max(ahead, 1), len(route_xy) - 1)
            with contextlib.redirect_stdout(io.StringIO()):
                bs.traf.swlnav[i] = True
                Route.direct(i, f"{f['acid']}W{ahead - 1}")

    def _leg_at(self, f: dict[str, Any], x: float, y: float) -> int:
        """Index of the route leg nearest to (x, y) (plane metres)."""
        r = f["route_xy"]
        a, b = r[:-1], r[1:]
        d = b - a
        ln2 = np.maximum((d**2).sum(axis=1), 1e-9)
        s = np.clip(((x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1]) / ln2, 0.0, 1.0)
        dist = np.hypot(a[:, 0] + s * d[:, 0] - x, a[:, 1] + s * d[:, 1] - y)
        return int(np.argmin(dist))
