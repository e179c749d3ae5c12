"""Independent verification of accepted contracts by flying them all at once in BlueSky.

Every accepted contract is flown in **one** BlueSky run: ``aircraft_per_contract`` aircraft per
contract take off at the operation's departure time from its origin (with a Gaussian position offset,
clipped to the initial-uncertainty disc) and follow its route with LNAV at its cruise speed plus a
speed error redrawn every ``speed_redraw_s`` (Gaussian, ``speed_sigma_mps``), or, with
``spread="uniform"``, the Monte-Carlo's own spread (take-off uniform in the disc, one speed per aircraft
uniform in cruise +- ``speed_spread_mps``). By default they keep to
their schedule (``schedule_tau_s``: at each redraw the speed command also corrects the along-track error
against cruise x time since departure over ``schedule_tau_s``, as a 4D-conformant operator would); with
``schedule_tau_s=None`` they fly free and the error accumulates. The along-track position is measured
from the aircraft's actual position (as GNSS gives it): projected, in a Lambert azimuthal equal-area
plane centred on the route's origin, on the route leg it is flying or the one before. Not from BlueSky's
integrated ground speed: BlueSky moves aircraft on a 6371-km sphere, so at 39 deg N an aircraft covers
0.24 % more true (WGS84) distance than that integral eastbound and 0.16 % less northbound (~2 m per
minute at 15 m/s), so a schedule kept on that integral drifts from the true one by tens of metres over
a flight.
BlueSky steps every ``simdt_s`` = 0.25 s (the service's Monte-Carlo uses 0.5 s): the planner's corner arcs
are chains of ~10-m legs, and at 19-20 m/s a 0.5-s step is one such leg, so BlueSky's waypoint switching
(at most one per step) makes an aircraft swing wide of the arc by a step-phase dependent amount, up to
16 m off the route (measured): a numerical artefact of the integration, not a behaviour of an aircraft
flying the arc, which the finer step removes. The uncertainty model above is not changed by it.
Turns: an aircraft of a contract whose flight model states a ``turn_radius_m`` banks
``max(25 deg, atan(v^2 / (g r)))`` for its own fastest commanded speed v (its speed, plus the schedule
keeper's ``schedule_max_mps``), so it turns no tighter than the promise allows, and no wider: at 30 m/s
BlueSky's 25-deg bank turns 197 m wide and cuts the planner's 50-m corner arcs. A contract that states
none (older contracts) is flown with the 25-deg bank.
It checks:

* samples outside every valid OV of their own contract (valid: ``time_start <= t <= time_end``;
  inside: footprint covers the point and the altitude is in the band);
* pairs of accepted contracts whose published Volume4Ds intersect in 4D
  (:func:`app.verification.pairwise.find_conflicts`, written independently of the planner);
* NFZ incursions: samples inside an NFZ of the airspace or inside a constraint active at that time,
  and planned routes whose segments cross an NFZ;
* the minimum horizontal separation between aircraft of different contracts;
* the one-shot rate: the share of accepted operations accepted on their first contract (no re-plan),
  read from the operation records.

Nothing here reuses the planner's or the service's geometry: inputs are the service's JSON (WGS84
lon/lat, RFC 3339 times, metres), footprints are tested in this module's own Lambert azimuthal
equal-area plane (pyproj) centred on the airspace, and BlueSky is driven directly in a spawned worker
process (initialised once, stdout silenced).
"""

from __future__ import annotations

import contextlib
import io
import math
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from pyproj import Transformer
from scipy.spatial import cKDTree

from app.verification.pairwise import (
    VolumeFormatError,
    conflicting_contracts,
    find_conflicts,
    rfc3339_seconds,
)


class VerificationError(RuntimeError):
    """The verification could not run (bad input, BlueSky failure)."""


# -------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class FlightModel:
    """How the verification fleet flies (metres, seconds, m/s)."""

    aircraft_per_contract: int = 5
    position_sigma_m: float = 5.0  # Gaussian offset of the take-off position
    initial_radius_m: float = 30.0  # ... clipped to this disc
    speed_sigma_mps: float = 0.3  # Gaussian error on the cruise speed
    speed_redraw_s: float = 10.0  # ... redrawn this often
    # "uniform": the Monte-Carlo's own spread instead: each aircraft flies cruise + U(-spread, +spread),
    # drawn once for the whole flight, and takes off uniformly in the initial disc (position_sigma_m
    # and speed_sigma_mps are then unused). "gaussian": the Gaussian model above.
    spread: str = "gaussian"
    speed_spread_mps: float = 1.0
    # Schedule keeping (4D conformance, like an RTA): at each redraw the speed command also corrects the
    # along-track error (true position projected on the route, module docstring) against the nominal
    # schedule (cruise x time since departure) over this many seconds, within +- schedule_max_mps.
    # None: free flight, the error accumulates.
    schedule_tau_s: float | None = 30.0
    schedule_max_mps: float = 2.0
    sample_s: float = 1.0
    simdt_s: float = 0.25  # BlueSky step: finer than the Monte-Carlo's (module docstring)
    aircraft_type: str = "AMZN"
    seed: int = 0
    max_flight_s: float = 3600.0  # an aircraft still flying after this long is stopped and counted

    def __post_init__(self) -> None:
        if self.aircraft_per_contract < 1:
            raise VerificationError("aircraft_per_contract must be >= 1")
        if not (self.simdt_s > 0 and self.sample_s >= self.simdt_s):
            raise VerificationError("need 0 < simdt_s <= sample_s")
        if abs(self.sample_s / self.simdt_s - round(self.sample_s / self.simdt_s)) > 1e-9:
            raise VerificationError("sample_s must be a whole multiple of simdt_s")
        if min(self.position_sigma_m, self.initial_radius_m, self.speed_sigma_mps, self.speed_spread_mps) < 0:
            raise VerificationError("uncertainties must be >= 0")
        if self.spread not in ("gaussian", "uniform"):
            raise VerificationError("spread must be 'gaussian' or 'uniform'")

    def describe(self) -> str:
        """One sentence stating how this fleet flies, from its own fields (for reports)."""
        if self.spread == "uniform":
            how = (
                f"each takes off uniformly in a {self.initial_radius_m:g}-m disc and flies one speed, "
                f"cruise + U(-{self.speed_spread_mps:g}, +{self.speed_spread_mps:g}) m/s, for the whole "
                "flight"
            )
        else:
            how = (
                f"take-off offset Gaussian sigma {self.position_sigma_m:g} m (clipped to "
                f"{self.initial_radius_m:g} m), speed cruise + N(0, {self.speed_sigma_mps:g} m/s) redrawn "
                f"every {self.speed_redraw_s:g} s"
            )
        keep = (
            f"with schedule keeping (the speed command corrects the along-track error against cruise x t "
            f"over tau = {self.schedule_tau_s:g} s, within +-{self.schedule_max_mps:g} m/s, every "
            f"{self.speed_redraw_s:g} s)"
            if self.schedule_tau_s
            else "without schedule keeping (free flight: the along-track error accumulates)"
        )
        return (
            f"{self.aircraft_per_contract} {self.aircraft_type} per contract: {how}, {keep}; BlueSky step "
            f"{self.simdt_s:g} s, positions every {self.sample_s:g} s"
        )


@dataclass(frozen=True)
class ContractFlight:
    """One accepted contract to fly: route (WGS84 lon/lat), departure (POSIX s), speed, altitude, OVs."""

    operation_id: str
    waypoints: np.ndarray  # (n, 2) lon, lat
    departure: float
    cruise_speed_mps: float
    altitude_m: float
    volumes: list[dict[str, Any]]  # published F3548 Volume4D dicts
    turn_radius_m: float | None = None  # the stated flight model's (module docstring); None: 25-deg bank


@dataclass(frozen=True)
class Snapshot:
    """What the service publishes, as plain JSON: airspace, constraints, operations, accepted volumes."""

    airspace: dict[str, Any]
    constraints: list[dict[str, Any]]
    operations: list[dict[str, Any]]
    volumes: dict[str, list[dict[str, Any]]]  # operation id -> published F3548 Volume4Ds


@dataclass
class VerificationReport:
    contracts: int
    aircraft: int
    samples: int
    samples_outside_own_ov: int
    inside_share: float
    outside_by_contract: dict[str, int]
    outside_diagnostics: dict[str, Any]
    intersecting_contract_pairs: int
    intersecting_volume_pairs: int
    intersecting_pairs: list[tuple[str, str]]
    nfz_incursion_samples: int
    routes_crossing_nfz: int
    min_horizontal_separation_m: float | None
    min_separation_at: dict[str, Any] | None
    accepted: int
    accepted_first_contract: int
    one_shot_rate: float | None
    contracted: int  # decided operations that were planned and went to contract generation
    first_contract_rate: float | None  # accepted on the first contract / contracted
    rejected: int
    unfinished_aircraft: int
    seconds: dict[str, float] = field(default_factory=dict)
    model: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["intersecting_pairs"] = [list(p) for p in self.intersecting_pairs]
        return out


def parse_time(value: str) -> float:
    """RFC 3339 (with a zone) -> POSIX seconds."""
    try:
        return rfc3339_seconds(value)
    except VolumeFormatError as exc:
        raise VerificationError(str(exc)) from None


def contract_volumes(feature_collection: Mapping[str, Any]) -> list[dict[str, Any]]:
    """``GET /operations/{id}/contract`` (GeoJSON OVs) -> F3548 Volume4D dicts, written out here."""
    out = []
    for f in feature_collection.get("features", []):
        p, g = f["properties"], f["geometry"]
        if g["type"] != "Polygon":
            raise VerificationError(f"contract footprint is a {g['type']}, expected a Polygon")
        ring = g["coordinates"][0][:-1]
        out.append(
            {
                "volume": {
                    "outline_polygon": {"vertices": [{"lng": x, "lat": y} for x, y in ring]},
                    "altitude_lower": {"value": p["altitude_lower_m"], "reference": "W84", "units": "M"},
                    "altitude_upper": {"value": p["altitude_upper_m"], "reference": "W84", "units": "M"},
                },
                "time_start": {"value": p["time_start"], "format": "RFC3339"},
                "time_end": {"value": p["time_end"], "format": "RFC3339"},
            }
        )
    return out


def fetch_snapshot(client: Any, operation_ids: set[str] | None = None, on_progress: Any = None) -> Snapshot:
    """Read everything from a running service through its HTTP API (``client``: an httpx.Client).

    With ``operation_ids`` only those operations are kept (e.g. one benchmark run's).
    The published volumes come from the F3548 endpoint ``GET /uss/v1/operational_intents/{id}`` when it
    answers (it needs the ``utm.strategic_coordination`` scope), else from the contract GeoJSON.
    """

    def get(path: str, **params: Any) -> Any:
        r = client.get(path, params=params)
        r.raise_for_status()
        return r.json()

    airspace = get("/airspace")
    constraints = get("/constraints").get("features", [])
    ops: list[dict[str, Any]] = []
    while True:
        page = get("/operations", limit=1000, offset=len(ops))["operations"]
        ops.extend(page)
        if len(page) < 1000:
            break
    if operation_ids is not None:
        ops = [o for o in ops if o["id"] in operation_ids]
    volumes: dict[str, list[dict[str, Any]]] = {}
    use_uss = True
    accepted = [o for o in ops if o["state"] == "Accepted"]
    for k, op in enumerate(accepted):
        vols = None
        if use_uss:
            r = client.get(f"/uss/v1/operational_intents/{op['id']}")
            if r.status_code == 200:
                vols = r.json()["operational_intent"]["details"]["volumes"]
            else:
                use_uss = False
        if vols is None:
            vols = contract_volumes(get(f"/operations/{op['id']}/contract"))
        volumes[op["id"]] = vols
        if on_progress is not None:
            on_progress(k + 1, len(accepted))
    return Snapshot(airspace=airspace, constraints=constraints, operations=ops, volumes=volumes)


def flights_of(snapshot: Snapshot) -> list[ContractFlight]:
    """The accepted operations with their routes and published volumes."""
    out = []
    for op in snapshot.operations:
        if op["state"] != "Accepted" or op["id"] not in snapshot.volumes:
            continue
        if not op.get("route") or not op.get("departure"):
            raise VerificationError(f"accepted operation {op['id']} has no route or departure")
        out.append(
            ContractFlight(
                operation_id=op["id"],
                waypoints=np.asarray(op["route"]["coordinates"], dtype=float)[:, :2],
                departure=parse_time(op["departure"]),
                cruise_speed_mps=float(op["cruise_speed_mps"]),
                altitude_m=(float(op["altitude_lower_m"]) + float(op["altitude_upper_m"])) / 2.0,
                volumes=snapshot.volumes[op["id"]],
                turn_radius_m=(op.get("flight_model") or {}).get("turn_radius_m"),
            )
        )
    return out


# -------------------------------------------------------------------- flying (BlueSky)


@dataclass
class Samples:
    """Flown positions: one row per sample (contract index, aircraft index, POSIX t, lon, lat, alt m)."""

    contract: np.ndarray
    aircraft: np.ndarray
    t: np.ndarray
    lon: np.ndarray
    lat: np.ndarray
    alt: np.ndarray
    unfinished: int = 0


def _plan(flights: Sequence[ContractFlight], model: FlightModel) -> dict[str, Any]:
    """The fleet as plain data (random draws made here, seeded): what the BlueSky worker flies."""
    rng = np.random.default_rng(model.seed)
    t0 = math.floor(min(f.departure for f in flights))
    m = model.aircraft_per_contract
    aircraft = []
    for c, f in enumerate(flights):
        lon0, lat0 = f.waypoints[0]
        coslat = math.cos(math.radians(lat0))
        rx, ry = _Plane(float(lon0), float(lat0)).xy(f.waypoints[:, 0], f.waypoints[:, 1])
        duration = _route_length_m(f.waypoints) / max(f.cruise_speed_mps, 0.5)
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


def _progress_m(route_xy: np.ndarray, leg: int, x: float, y: float) -> float:
    """Along-route distance (m) of (x, y): its projection on leg ``leg`` or ``leg - 1``, the nearer.

    Legs are ``route_xy[j] -> route_xy[j + 1]``; the projection is clipped to the leg, except behind the
    origin and beyond the destination.
    """
    d = np.diff(route_xy, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(length)])
    best, out = math.inf, 0.0
    for j in (leg - 1, leg):
        if not 0 <= j < len(length) or length[j] <= 0:
            continue
        u = d[j] / length[j]
        a = float((x - route_xy[j, 0]) * u[0] + (y - route_xy[j, 1]) * u[1])
        a = max(a, 0.0) if j > 0 else a
        a = min(a, float(length[j])) if j < len(length) - 1 else a
        dist = math.hypot(x - (route_xy[j, 0] + a * u[0]), y - (route_xy[j, 1] + a * u[1]))
        if dist < best:
            best, out = dist, float(cum[j] + a)
    return out


def _route_length_m(lonlat: np.ndarray) -> float:
    lat = np.radians(lonlat[:, 1])
    dx = np.diff(lonlat[:, 0]) * 111_320.0 * np.cos(lat[:-1])
    dy = np.diff(lonlat[:, 1]) * 111_320.0
    return float(np.hypot(dx, dy).sum())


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
    planes: dict[tuple[float, float], _Plane] = {}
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
                        plane = planes.setdefault(key, _Plane(*key))
                        px, py = plane.xy(bs.traf.lon[i], bs.traf.lat[i])
                        leg = int(bs.traf.ap.route[i].iactwp)  # flying leg: waypoint leg -> leg + 1
                        s_m = _progress_m(route_xy[j], leg, float(px), float(py))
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
    proc = ctx.Process(target=_worker, args=(child, _plan(flights, model), str(workdir)), daemon=True)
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


# -------------------------------------------------------------------- checks (own geometry)


class _Plane:
    """A Lambert azimuthal equal-area plane (metres) centred at (lon0, lat0)."""

    def __init__(self, lon0: float, lat0: float) -> None:
        self._tr = Transformer.from_crs(
            "EPSG:4326", f"+proj=laea +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m", always_xy=True
        )

    def xy(self, lon: Any, lat: Any) -> tuple[np.ndarray, np.ndarray]:
        x, y = self._tr.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return np.asarray(x), np.asarray(y)

    def polygon(self, rings: Sequence[Sequence[Sequence[float]]]) -> shapely.Polygon:
        shells = [np.column_stack(self.xy(np.asarray(r)[:, 0], np.asarray(r)[:, 1])) for r in rings]
        return shapely.Polygon(shells[0], shells[1:])


def _plane_for(airspace: Mapping[str, Any]) -> _Plane:
    pts = []
    for f in airspace.get("features", []):
        g = f.get("geometry") or {}
        if g.get("type") == "Polygon":
            pts.extend(g["coordinates"][0])
        elif g.get("type") == "Point":
            pts.append(g["coordinates"])
    if not pts:
        raise VerificationError("the airspace has no geometry")
    a = np.asarray(pts, dtype=float)[:, :2]
    return _Plane(float((a[:, 0].min() + a[:, 0].max()) / 2), float((a[:, 1].min() + a[:, 1].max()) / 2))


def samples_outside_own_ov(
    samples: Samples, flights: Sequence[ContractFlight], plane: _Plane
) -> tuple[int, dict[str, int], dict[str, Any]]:
    """Samples not inside any valid OV of their own contract (footprint covers, altitude in band).

    Returns (count, count per operation id, diagnostics of the outside samples: ``no_valid_ov`` (no OV
    of the contract is valid at that time), ``altitude`` (valid OVs, none with the altitude),
    ``footprint`` (valid OVs, none covering the point) with the distances in metres to the nearest valid
    footprint, and the times since departure in seconds).
    """
    x, y = plane.xy(samples.lon, samples.lat)
    n = len(x)
    inside = np.zeros(n, dtype=bool)
    any_valid = np.zeros(n, dtype=bool)
    alt_ok = np.zeros(n, dtype=bool)
    gap = np.full(n, np.inf)
    for c, f in enumerate(flights):
        mine = np.flatnonzero(samples.contract == c)
        if not len(mine):
            continue
        for v in f.volumes:
            t0, t1 = parse_time(v["time_start"]["value"]), parse_time(v["time_end"]["value"])
            vol = v["volume"]
            z0, z1 = float(vol["altitude_lower"]["value"]), float(vol["altitude_upper"]["value"])
            sel = mine[(samples.t[mine] >= t0) & (samples.t[mine] <= t1) & ~inside[mine]]
            any_valid[sel] = True
            sel = sel[(samples.alt[sel] >= z0) & (samples.alt[sel] <= z1)]
            alt_ok[sel] = True
            if not len(sel):
                continue
            ring = [[q["lng"], q["lat"]] for q in vol["outline_polygon"]["vertices"]]
            poly = plane.polygon([ring])
            hit = shapely.intersects_xy(poly, x[sel], y[sel])
            inside[sel] |= hit
            miss = sel[~hit]
            if len(miss):
                d = shapely.distance(poly, shapely.points(x[miss], y[miss]))
                gap[miss] = np.minimum(gap[miss], d)
    out = ~inside
    by: dict[str, int] = {}
    for c in np.unique(samples.contract[out]).tolist():
        by[flights[c].operation_id] = int(((samples.contract == c) & out).sum())
    foot = out & alt_ok
    dep = np.array([f.departure for f in flights])
    since = samples.t - dep[samples.contract] if len(flights) else samples.t
    diag: dict[str, Any] = {
        "no_valid_ov": int((out & ~any_valid).sum()),
        "altitude": int((out & any_valid & ~alt_ok).sum()),
        "footprint": int(foot.sum()),
        "footprint_gap_m": _quantiles(gap[foot]),
        "seconds_since_departure": _quantiles(since[out]),
        "metres_from_a_turn_waypoint": _quantiles(_turn_distance(samples, flights, plane, x, y, out)),
    }
    return int(out.sum()), by, diag


def _turn_distance(
    samples: Samples,
    flights: Sequence[ContractFlight],
    plane: _Plane,
    x: np.ndarray,
    y: np.ndarray,
    sel: np.ndarray,
) -> np.ndarray:
    """Distance (m) of the selected samples to the nearest interior (turn) waypoint of their route."""
    out = np.full(int(sel.sum()), np.inf)
    idx = np.flatnonzero(sel)
    for c, f in enumerate(flights):
        k = samples.contract[idx] == c
        if not k.any() or len(f.waypoints) < 3:
            continue
        wx, wy = plane.xy(f.waypoints[1:-1, 0], f.waypoints[1:-1, 1])
        d = np.hypot(x[idx[k], None] - wx[None, :], y[idx[k], None] - wy[None, :]).min(axis=1)
        out[k] = d
    return out[np.isfinite(out)]


def _quantiles(a: np.ndarray) -> dict[str, float] | None:
    if not len(a):
        return None
    q = np.quantile(a, [0.0, 0.5, 0.95, 1.0])
    return {"min": float(q[0]), "median": float(q[1]), "p95": float(q[2]), "max": float(q[3])}


def nfz_incursions(
    samples: Samples, flights: Sequence[ContractFlight], snapshot: Snapshot, plane: _Plane
) -> tuple[int, int]:
    """(samples inside an NFZ or an active constraint, routes whose segments cross an NFZ)."""
    x, y = plane.xy(samples.lon, samples.lat)
    hit = np.zeros(len(x), dtype=bool)
    static = []
    for f in snapshot.airspace.get("features", []):
        p = f.get("properties") or {}
        if p.get("kind") != "nfz":
            continue
        poly = plane.polygon(f["geometry"]["coordinates"])
        static.append(poly)
        sel = np.ones(len(x), dtype=bool)
        if p.get("time_start"):
            sel &= samples.t >= parse_time(p["time_start"])
        if p.get("time_end"):
            sel &= samples.t <= parse_time(p["time_end"])
        _mark_inside(hit, poly, x, y, samples.alt, sel, p)
    for f in snapshot.constraints:
        p = f["properties"]
        poly = plane.polygon(f["geometry"]["coordinates"])
        sel = (samples.t >= parse_time(p["time_start"])) & (samples.t <= parse_time(p["time_end"]))
        _mark_inside(hit, poly, x, y, samples.alt, sel, p)
    crossing = 0
    if static:
        nfz = shapely.union_all(static)
        for f in flights:
            line = shapely.LineString(np.column_stack(plane.xy(f.waypoints[:, 0], f.waypoints[:, 1])))
            crossing += bool(line.intersects(nfz) and not line.touches(nfz))
    return int(hit.sum()), crossing


def _mark_inside(
    hit: np.ndarray,
    poly: shapely.Polygon,
    x: np.ndarray,
    y: np.ndarray,
    alt: np.ndarray,
    sel: np.ndarray,
    props: Mapping[str, Any],
) -> None:
    """Set ``hit`` for the samples of ``sel`` inside ``poly`` (plane metres) and inside the altitude band
    ``altitude_lower_m`` / ``altitude_upper_m`` of ``props`` where given (metres; ``sel`` is narrowed)."""
    if props.get("altitude_lower_m") is not None:
        sel &= alt >= float(props["altitude_lower_m"])
    if props.get("altitude_upper_m") is not None:
        sel &= alt <= float(props["altitude_upper_m"])
    idx = np.flatnonzero(sel)
    hit[idx] |= shapely.contains_xy(poly, x[idx], y[idx])


def min_horizontal_separation(
    samples: Samples, flights: Sequence[ContractFlight], plane: _Plane, per_contract: int
) -> tuple[float | None, dict[str, Any] | None]:
    """Smallest horizontal distance (m) between aircraft of different contracts at the same sample time."""
    if not len(samples.t):
        return None, None
    x, y = plane.xy(samples.lon, samples.lat)
    best, where = math.inf, None
    order = np.argsort(samples.t, kind="stable")
    ts = samples.t[order]
    cuts = np.flatnonzero(np.diff(ts)) + 1
    k = per_contract + 1  # among k nearest, at least one belongs to another contract (if any exists)
    for grp in np.split(order, cuts):
        if len(np.unique(samples.contract[grp])) < 2:
            continue
        pts = np.column_stack([x[grp], y[grp]])
        d, j = cKDTree(pts).query(pts, k=min(k, len(grp)))
        d, j = np.atleast_2d(d), np.atleast_2d(j)
        other = samples.contract[grp][j] != samples.contract[grp][:, None]
        d = np.where(other, d, np.inf)
        m = np.unravel_index(np.argmin(d), d.shape)
        if d[m] < best:
            best = float(d[m])
            a, b = grp[m[0]], grp[j[m]]
            where = {
                "t": float(samples.t[a]),
                "operations": [
                    flights[samples.contract[a]].operation_id,
                    flights[samples.contract[b]].operation_id,
                ],
            }
    return (None, None) if where is None else (best, where)


def first_contract_share(operations: Sequence[Mapping[str, Any]]) -> tuple[int, float | None]:
    """(operations planned and decided by a contract, the share of them accepted on their first contract).

    Counted: Accepted ones and Rejected ones that had a route (rejected at the contract stage, after
    re-plans); intents rejected at planning (no route) never got a contract and are not counted.
    """
    contracted = [
        o for o in operations if o["state"] == "Accepted" or (o["state"] == "Rejected" and o.get("route"))
    ]
    first = sum(1 for o in contracted if o["state"] == "Accepted" and int(o.get("replans", 0)) == 0)
    return len(contracted), (first / len(contracted) if contracted else None)


def one_shot(operations: Sequence[Mapping[str, Any]]) -> tuple[int, int, float | None, int]:
    """(accepted, accepted on their first contract, the share, rejected) from the operation records."""
    accepted = [o for o in operations if o["state"] == "Accepted"]
    first = sum(1 for o in accepted if int(o.get("replans", 0)) == 0)
    rejected = sum(1 for o in operations if o["state"] == "Rejected")
    return len(accepted), first, (first / len(accepted) if accepted else None), rejected


# -------------------------------------------------------------------- all together


def verify(
    snapshot: Snapshot, model: FlightModel | None = None, workdir: Path | None = None
) -> VerificationReport:
    """Fly every accepted contract of ``snapshot`` and count what the module docstring lists."""
    model = model or FlightModel()
    seconds: dict[str, float] = {}
    t = time.perf_counter()
    flights = flights_of(snapshot)
    plane = _plane_for(snapshot.airspace)
    conflicts = find_conflicts({f.operation_id: f.volumes for f in flights})
    pairs = sorted(conflicting_contracts(conflicts))
    seconds["pairwise"] = time.perf_counter() - t
    t = time.perf_counter()
    samples = fly(flights, model, workdir)
    seconds["fly"] = time.perf_counter() - t
    t = time.perf_counter()
    outside, by, diag = samples_outside_own_ov(samples, flights, plane)
    nfz_samples, crossing = nfz_incursions(samples, flights, snapshot, plane)
    sep, at = min_horizontal_separation(samples, flights, plane, model.aircraft_per_contract)
    seconds["checks"] = time.perf_counter() - t
    accepted, first, rate, rejected = one_shot(snapshot.operations)
    contracted, first_rate = first_contract_share(snapshot.operations)
    n = len(samples.t)
    return VerificationReport(
        contracts=len(flights),
        aircraft=len(flights) * model.aircraft_per_contract,
        samples=n,
        samples_outside_own_ov=outside,
        inside_share=(n - outside) / n if n else 1.0,
        outside_by_contract=by,
        outside_diagnostics=diag,
        intersecting_contract_pairs=len(pairs),
        intersecting_volume_pairs=len(conflicts),
        intersecting_pairs=pairs,
        nfz_incursion_samples=nfz_samples,
        routes_crossing_nfz=crossing,
        min_horizontal_separation_m=sep,
        min_separation_at=at,
        accepted=accepted,
        accepted_first_contract=first,
        one_shot_rate=rate,
        contracted=contracted,
        first_contract_rate=first_rate,
        rejected=rejected,
        unfinished_aircraft=samples.unfinished,
        seconds=seconds,
        model=asdict(model),
    )
