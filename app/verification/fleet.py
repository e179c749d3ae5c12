"""Flying the verification fleet in BlueSky: the seeded fleet plan, and one BlueSky run of it in a
spawned worker process (initialised once, stdout silenced). See :mod:`app.verification.flights` for the
uncertainty model, the schedule keeping and the step."""

from __future__ import annotations

import contextlib
import io
import math
import multiprocessing as mp
import os
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from app.verification.model import ContractFlight, FlightModel, Samples, VerificationError
from app.verification.plane import Plane, progress_m, route_length_m


def fleet_plan(flights: Sequence[ContractFlight], model: FlightModel) -> dict[str, Any]:
    """The fleet as plain data (random draws made here, seeded): what the BlueSky worker flies."""
    rng = np.random.default_rng(model.seed)
    t0 = math.floor(min(f.departure for f in flights))
    m = model.aircraft_per_contract
    aircraft = []
    for c, f in enumerate(flights):
        lon0, lat0 = f.waypoints[0]
        coslat = math.cos(math.radians(lat0))
        rx, ry = Plane(float(lon0), float(lat0)).xy(f.waypoints[:, 0], f.waypoints[:, 1])
        duration = route_length_m(f.waypoints) / max(f.cruise_speed_mps, 0.5)
        n_draws = int(min(duration * 1.5, model.max_flight_s) / model.speed_redraw_s) + 2
        for a in range(m):
            if model.spread == "uniform":
                r = model.initial_radius_m * math.sqrt(rng.random())
                th = 2.0 * math.pi * rng.random()
                off = np.array([r * math.cos(th), r * math.sin(th)])
                own = f.cruise_speed_mps + rng.uniform(-model.speed_spread_mps, model.speed_spread_mps)
                speeds = np.full(n_draws, own)
            else:
                off = rng.normal(0.0, model.position_sigma_m, 2)
                r = float(np.hypot(*off))
                if r > model.initial_radius_m > 0:
                    off *= model.initial_radius_m / r
                speeds = f.cruise_speed_mps + rng.normal(0.0, model.speed_sigma_mps, n_draws)
            fastest = float(speeds.max()) + (model.schedule_max_mps if model.schedule_tau_s else 0.0)
            # BlueSky creates aircraft on its time grid: the first grid time at or after the departure,
            # already flown the fraction of a step along the first leg.
            depart_s = math.ceil((f.departure - t0) / model.simdt_s - 1e-9) * model.simdt_s
            late = depart_s - (f.departure - t0)
            (x1, y1) = f.waypoints[1]
            ex, ey = (x1 - lon0) * 111_320.0 * coslat, (y1 - lat0) * 111_320.0
            norm = math.hypot(ex, ey) or 1.0
            off = off + late * speeds[0] * np.array([ex, ey]) / norm
            aircraft.append(
                {
                    "contract": c,
                    "index": a,
                    "depart_s": depart_s,
                    "lon": lon0 + off[0] / (111_320.0 * coslat),
                    "lat": lat0 + off[1] / 111_320.0,
                    "waypoints": f.waypoints[1:].tolist(),
                    "alt": f.altitude_m,
                    "cruise": f.cruise_speed_mps,
                    "late_s": late,
                    "plane": [float(lon0), float(lat0)],
                    "route_xy": np.column_stack([rx, ry]).tolist(),  # origin included, plane metres
                    "speeds": np.maximum(speeds, 0.5).tolist(),
                    "bank_rad": bank_rad(fastest, f.turn_radius_m),
                }
            )
    return {"t0": t0, "aircraft": aircraft, "model": asdict(model)}


def bank_rad(speed_mps: float, turn_radius_m: float | None) -> float:
    """The bank angle (radians) that turns no wider than ``turn_radius_m`` at ``speed_mps``: at least
    BlueSky's 25 degrees, at most 80; 25 degrees when no radius is stated."""
    default = math.radians(25.0)
    if turn_radius_m is None:
        return default
    need = math.atan(speed_mps * speed_mps / (9.80665 * float(turn_radius_m)))
    return max(default, min(math.radians(80.0), need))


def _fly_in_bluesky(plan: dict[str, Any], workdir: str) -> dict[str, Any]:
    """Runs in the worker process: one BlueSky run with every aircraft, sampled every sample_s."""
    model = plan["model"]
    with contextlib.redirect_stdout(io.StringIO()):
        import bluesky as bs

        bs.init(mode="sim", detached=True, workdir=workdir)
        from bluesky.core import simtime
        from bluesky.tools import aero, geo
        from bluesky.traffic.route import Route

        simdt = float(model["simdt_s"])
        bs.settings.simdt = simdt
        bs.sim.reset()
        simtime.setdt(simdt)
        bs.sim.simdt = simdt
        bs.sim.op()

    fleet = sorted(plan["aircraft"], key=lambda a: a["depart_s"])
    n = len(fleet)
    steps_per_sample = round(model["sample_s"] / simdt)
    redraw_steps = max(1, round(model["speed_redraw_s"] / simdt))
    created = np.zeros(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    created_at = np.zeros(n, dtype=np.int64)  # step of creation
    bs_index = np.full(n, -1, dtype=np.int64)
    planes: dict[tuple[float, float], Plane] = {}
    route_xy = [np.asarray(a["route_xy"], dtype=float) for a in fleet]
    tau = model["schedule_tau_s"]
    rec: dict[str, list[np.ndarray]] = {k: [] for k in ("who", "t", "lat", "lon", "alt")}
    nxt = 0
    step = 0
    max_steps = round((fleet[-1]["depart_s"] + model["max_flight_s"]) / simdt) + 1
    while step <= max_steps:
        t = step * simdt
        # take-offs due now
        while nxt < n and fleet[nxt]["depart_s"] <= t + 1e-9:
            a = fleet[nxt]
            acid = f"V{nxt}"
            lat, lon, alt = a["lat"], a["lon"], a["alt"]
            wlon, wlat = a["waypoints"][0]
            hdg, _ = geo.qdrdist(lat, lon, wlat, wlon)
            v = a["speeds"][0]
            with contextlib.redirect_stdout(io.StringIO()):
                bs.traf.cre(acid, model["aircraft_type"], lat, lon, float(hdg) % 360.0, alt, 15.0)
                i = bs.traf.id.index(acid)
                bs.traf.ap.bankdef[i] = a["bank_rad"]  # before Route.direct, which sizes the turns
                route = bs.traf.ap.route[i]
                for k, (x, y) in enumerate(a["waypoints"]):
                    route.addwpt(i, f"{acid}W{k}", Route.wplatlon, float(y), float(x), -999.0, -999.0)
                Route.direct(i, f"{acid}W0")
            cas = float(aero.vtas2cas(v, alt))
            bs.traf.swlnav[i] = True
            bs.traf.swvnav[i] = False
            bs.traf.swvnavspd[i] = False
            bs.traf.selalt[i] = alt
            bs.traf.selspd[i] = cas
            bs.traf.tas[i], bs.traf.cas[i], bs.traf.gs[i] = v, cas, v
            bs_index[nxt] = i
            created[nxt] = True
            created_at[nxt] = step
            nxt += 1
        live = created & ~done
        if step % steps_per_sample == 0 and live.any():
            idx = bs_index[live]
            flying = bs.traf.swlnav[idx]
            who = np.flatnonzero(live)
            done[who[~flying]] = True  # passed the last waypoint: arrived
            who, idx = who[flying], idx[flying]
            if len(who):
                rec["who"].append(who)
                rec["t"].append(np.full(len(who), t))
                rec["lat"].append(bs.traf.lat[idx].copy())
                rec["lon"].append(bs.traf.lon[idx].copy())
                rec["alt"].append(bs.traf.alt[idx].copy())
        live = created & ~done
        if live.any():
            age = step - created_at[live]
            due = (age > 0) & (age % redraw_steps == 0)
            if due.any():
                for j in np.flatnonzero(live)[due]:
                    a = fleet[j]
                    k = min(int((step - created_at[j]) // redraw_steps), len(a["speeds"]) - 1)
                    i = bs_index[j]
                    v = a["speeds"][k]
                    if tau:
                        key = (a["plane"][0], a["plane"][1])
                        plane = planes.setdefault(key, Plane(*key))
                        px, py = plane.xy(bs.traf.lon[i], bs.traf.lat[i])
                        leg = int(bs.traf.ap.route[i].iactwp)  # flying leg: waypoint leg -> leg + 1
                        s_m = progress_m(route_xy[j], leg, float(px), float(py))
                        behind = a["cruise"] * ((step - created_at[j]) * simdt + a["late_s"]) - s_m
                        v += float(
                            np.clip(behind / tau, -model["schedule_max_mps"], model["schedule_max_mps"])
                        )
                    bs.traf.selspd[i] = float(aero.vtas2cas(max(v, 0.5), bs.traf.alt[i]))
        if nxt >= n and not live.any():
            break
        with contextlib.redirect_stdout(io.StringIO()):
            bs.sim.step()
        step += 1
        if abs(bs.sim.simt - step * simdt) > 1e-6:
            raise VerificationError(f"BlueSky clock at {bs.sim.simt} s, expected {step * simdt} s")
    unfinished = int((created & ~done).sum() + (n - created.sum()))
    cat = {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in rec.items()}
    who = cat["who"].astype(np.int64)
    return {
        "contract": np.array([fleet[j]["contract"] for j in who], dtype=np.int64),
        "aircraft": who,
        "t": cat["t"] + plan["t0"],
        "lon": cat["lon"],
        "lat": cat["lat"],
        "alt": cat["alt"],
        "unfinished": unfinished,
    }


def _worker(conn: Any, plan: dict[str, Any], workdir: str) -> None:
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - for the life of this process
    try:
        conn.send(("ok", _fly_in_bluesky(plan, workdir)))
    except Exception as exc:  # reported to the parent
        import traceback

        conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))


def fly(flights: Sequence[ContractFlight], model: FlightModel, workdir: Path | None = None) -> Samples:
    """Fly ``flights`` in one BlueSky run in a fresh spawned process and return the samples."""
    if not flights:
        z = np.zeros(0)
        return Samples(z.astype(np.int64), z.astype(np.int64), z, z, z, z)
    workdir = workdir or Path(os.environ.get("UAM_CACHE_DIR", Path.home() / ".cache" / "uam-bluesky"))
    workdir.mkdir(parents=True, exist_ok=True)
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_worker, args=(child, fleet_plan(flights, model), str(workdir)), daemon=True)
    proc.start()
    try:
        status, out = parent.recv()
    except EOFError:
        raise VerificationError(f"the BlueSky process died (exit code {proc.exitcode})") from None
    finally:
        proc.join(timeout=10)
        if proc.is_alive():
            proc.kill()
    if status != "ok":
        raise VerificationError(f"BlueSky flight failed: {out}")
    return Samples(**out)
