"""``python -m app fly``: fly accepted operations in BlueSky and stream their telemetry to the service.

Takes operations (ids, or every Accepted one of the caller with ``--all``), activates each one
(``POST /operations/{id}/activate?ovn=…``) when the activation window around its departure opens,
flies them in BlueSky (:mod:`app.adapters.live_flight`: 30-m take-off disc, cruise +- 1 m/s, schedule
keeping), posts their position reports (``POST /operations/{id}/telemetry``) in real time, or in
scaled time with ``--speedup``, and ends each one on arrival (``POST /operations/{id}/end``). Like an
aircraft, a flight reports from its activation on: on its pad (its take-off point, ground speed 0)
until the departure, at the same cadence as in flight.

``--deviate K --by METRES`` steers K of them (chosen with ``--seed``) METRES off their route
``--deviate-at`` seconds after departure for ``--deviate-for`` seconds; ``--speed-fault MPS`` makes
the K fly cruise + MPS without schedule keeping instead. It prints: detections (a deviation is
detected when the service answers Nonconforming or Contingent for it after the deviation began), the
delay from the deviation's start to the first report the service flagged (simulated seconds), false
alarms by phase (pad, air: Nonconforming on a flight not deviated, or before its deviation, counted
from each operation's event history after the flight, :mod:`app.cli.fly_summary`), the ingest
throughput and latency, and the latency from posting the batch to the state-change answer (the state
change and its outbox notifications are committed with the batch).

In scaled time the simulated clock starts at the first activation (even when that is still ahead) and
the reports carry the simulated times, ahead of the wall clock: the service must allow them
(``CONFORMANCE_MAX_FUTURE_S``) and the early activations (``CONFORMANCE_ACTIVATE_BEFORE_S``).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import random
import time
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from typing import Any

from app.cli import CliError
from app.cli.fly_summary import Flight, Summary, Traffic, alarms_of, print_summary

IN_FLIGHT = ("Activated", "Nonconforming", "Contingent")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly accepted operations in BlueSky and stream their telemetry")
    p.add_argument("operations", nargs="*", help="operation ids (default with --all: all your Accepted ones)")
    p.add_argument("--all", action="store_true", help="every Accepted operation of the token's subject")
    p.add_argument("--url", default=os.environ.get("UAM_URL", "http://127.0.0.1:8000"))
    p.add_argument("--token", default=os.environ.get("UAM_TOKEN"), help="bearer token (or $UAM_TOKEN)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--batch-s", type=int, default=1, help="seconds of reports per POST per operation")
    p.add_argument("--deviate", type=int, default=0, metavar="K", help="deviate K of the flights")
    p.add_argument("--by", type=float, default=80.0, metavar="METRES", help="lateral deviation, metres")
    p.add_argument("--speed-fault", type=float, default=None, metavar="MPS", help="speed fault instead")
    p.add_argument("--deviate-at", type=float, default=40.0, help="seconds after departure")
    p.add_argument("--deviate-for", type=float, default=30.0, help="seconds (0: to the end)")
    p.add_argument("--activate-lead-s", type=float, default=20.0, help="activate this long before departure")
    p.add_argument("--no-end", action="store_true", help="do not end the operations on arrival")
    p.add_argument("--threads", type=int, default=8, help="concurrent HTTP posts")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=run)


def _iso(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat().replace("+00:00", "Z")


def _parse(value: str) -> float:
    return datetime.fromisoformat(value.replace("Z", "+00:00")).timestamp()


def _subject(token: str | None) -> str | None:
    if not token or token.count(".") != 2:
        return None
    part = token.split(".")[1]
    try:
        return json.loads(base64.urlsafe_b64decode(part + "=" * (-len(part) % 4))).get("sub")
    except ValueError:
        return None


class Client:
    """The few service calls the flying client makes (httpx, bearer token)."""

    def __init__(self, url: str, token: str | None, threads: int) -> None:
        import httpx

        headers = {"Authorization": f"Bearer {token}"} if token else {}
        limits = httpx.Limits(max_connections=threads + 2, max_keepalive_connections=threads + 2)
        self.http = httpx.Client(base_url=url.rstrip("/"), headers=headers, timeout=30.0, limits=limits)

    def get(self, path: str, **params: Any) -> Any:
        r = self.http.get(path, params=params)
        if r.status_code >= 400:
            raise CliError(f"GET {path}: {r.status_code} {_detail(r)}")
        return r.json()

    def post(self, path: str, body: Any = None, **params: Any) -> tuple[int, Any, float]:
        t = time.perf_counter()
        r = self.http.post(path, params=params, json=body)
        dt = time.perf_counter() - t
        try:
            data = r.json()
        except ValueError:
            data = {"detail": r.text}
        return r.status_code, data, dt


def _detail(r: Any) -> str:
    try:
        return str(r.json().get("detail", r.text))
    except ValueError:
        return r.text[:200]


def load_operations(
    client: Client, ids: list[str], all_mine: bool, token: str | None
) -> list[dict[str, Any]]:
    if ids:
        ops = [client.get(f"/operations/{i}") for i in ids]
    elif all_mine:
        params: dict[str, Any] = {"state": "Accepted", "limit": 1000}
        sub = _subject(token)
        if sub:
            params["owner"] = sub
        ops = client.get("/operations", **params)["operations"]
    else:
        raise CliError("give operation ids or --all")
    bad = [o["id"] for o in ops if o["state"] not in ("Accepted",) + IN_FLIGHT]
    if bad:
        raise CliError(f"not Accepted: {', '.join(bad)}")
    if not ops:
        raise CliError("no Accepted operation to fly")
    return ops


def run(args: argparse.Namespace) -> int:
    if args.speedup <= 0 or args.batch_s < 1 or args.threads < 1:
        raise CliError("--speedup must be > 0, --batch-s and --threads >= 1")
    client = Client(args.url, args.token, args.threads)
    ops = load_operations(client, list(args.operations), args.all, args.token)
    summary = fly(client, ops, args)
    out = summary.to_dict()
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print_summary(out)
    return 0 if not summary.errors else 1


def _deviations(ops: list[dict[str, Any]], args: argparse.Namespace) -> dict[str, Any]:
    from app.adapters.live_flight import Deviation

    if args.deviate < 0 or args.deviate > len(ops):
        raise CliError(f"--deviate must be between 0 and the {len(ops)} flights")
    chosen = random.Random(args.seed).sample([o["id"] for o in ops], args.deviate)
    duration = None if args.deviate_for <= 0 else args.deviate_for
    if args.speed_fault is not None:
        return {k: Deviation("speed", args.deviate_at, args.speed_fault, duration) for k in chosen}
    return {k: Deviation("lateral", args.deviate_at, args.by, duration) for k in chosen}


def _take_off_radius(op: dict[str, Any]) -> float | None:
    """The take-off scatter: 30 m, or the contract's promised disc when that is smaller."""
    fm = op.get("flight_model") or {}
    r = fm.get("initial_radius_m")
    return None if r is None else min(30.0, float(r))


def fly(client: Client, ops: list[dict[str, Any]], args: argparse.Namespace) -> Summary:
    """Fly the operations to the end and return what was measured (module docstring)."""
    from app.adapters.live_flight import LiveAircraft, LiveFlight, live_fleet

    deviations = _deviations(ops, args)
    aircraft = [
        LiveAircraft(
            key=o["id"],
            waypoints=[c[:2] for c in o["route"]["coordinates"]],
            departure=_parse(o["departure"]),
            cruise_mps=float(o["cruise_speed_mps"]),
            altitude_m=(float(o["altitude_lower_m"]) + float(o["altitude_upper_m"])) / 2.0,
            initial_radius_m=_take_off_radius(o),
            turn_radius_m=(o.get("flight_model") or {}).get("turn_radius_m"),
        )
        for o in ops
    ]
    flights = {
        o["id"]: Flight(o["id"], o["ovn"], _parse(o["departure"]), o["state"], deviations.get(o["id"]))
        for o in ops
    }
    traffic = Traffic()
    # each aircraft reports on its pad from its activation on (activate_lead_s before its departure)
    live = LiveFlight(aircraft, live_fleet(seed=args.seed), deviations, pad_s=args.activate_lead_s)
    live.start()
    pool = ThreadPoolExecutor(args.threads)
    try:
        wall_s = _loop(client, live, flights, args, traffic, pool)
        for f in flights.values():  # the alarms as the service recorded them, the janitor's too
            if f.activated:
                f.alarms = alarms_of(_events(client, f, traffic), f.departure)
    finally:
        pool.shutdown(wait=True)
        live.close()
    return Summary(list(flights.values()), traffic, wall_s)


def _events(client: Client, f: Flight, traffic: Traffic) -> list[dict[str, Any]]:
    """The operation's whole event history (``GET /operations/{id}/events``, oldest first)."""
    out: list[dict[str, Any]] = []
    while True:
        try:
            page = client.get(f"/operations/{f.id}/events", after=out[-1]["id"] if out else 0)["events"]
        except CliError as exc:
            traffic.errors.append(str(exc))
            return out
        out.extend(page)
        if len(page) < 1000:
            return out


def _loop(
    client: Client,
    live: Any,
    flights: dict[str, Flight],
    args: argparse.Namespace,
    traffic: Traffic,
    pool: ThreadPoolExecutor,
) -> float:
    """Fly until every flight is done; returns the wall seconds from the simulated clock's start."""
    wall0 = time.time()
    sim0 = max(wall0, live.t0)  # the simulated clock starts at the first activation (or now)
    if sim0 > wall0 and args.speedup == 1.0:
        time.sleep(sim0 - wall0)  # real time: nothing departs before the first activation, wait
        wall0 = time.time()
    first_dep = min(f.departure for f in flights.values())
    est_end = max(f.departure for f in flights.values()) + 900.0
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=int(est_end - first_dep), unit="sim s", desc="flying", leave=False)
    target = sim0
    done = False
    interval = args.batch_s / args.speedup  # wall seconds between two posts of one flight
    pending: list[Any] = []
    while not done:
        target += args.batch_s
        wall_due = wall0 + (target - sim0) / args.speedup
        if (delay := wall_due - time.time()) > 0:
            time.sleep(delay)
        # activations go out with the flight's posts (first), so a slow answer does not hold the clock
        activate = set()
        for f in flights.values():
            if not f.activated and f.state == "Accepted" and target >= f.departure - args.activate_lead_s:
                activate.add(f.id)
                f.activated = True
            elif f.state in IN_FLIGHT:
                f.activated = True
        adv = live.advance(target)  # BlueSky flies this interval while the last one's posts go out
        for fut in pending:  # the last interval's posts (and ends) are answered: states are current
            fut.result()
        by_key: dict[str, list[Any]] = defaultdict(list)
        for s in adv.samples:
            by_key[s.key].append(s)
        arrived = set(adv.arrived) if not args.no_end else set()
        # each flight posts at its own phase of the interval (aircraft report on their own clocks,
        # not all at one instant); a phase already past posts at once
        keys = sorted(set(by_key) | arrived | activate)
        start = wall_due
        pending = [
            pool.submit(
                _post_then_end,
                client,
                flights[k],
                by_key.get(k, []),
                traffic,
                start + interval * i / len(keys),
                k in arrived,
                k in activate,
            )
            for i, k in enumerate(keys)
        ]
        if bar is not None:
            bar.n = int(min(max(adv.sim_time - first_dep, 0), bar.total))
            bar.refresh()
        done = adv.done
    for fut in pending:
        fut.result()
    if bar is not None:
        bar.close()
    return time.time() - wall0


def _post_then_end(
    client: Client, f: Flight, batch: list[Any], traffic: Traffic, due: float, end: bool, activate: bool
) -> None:
    """At wall time ``due``: activate the flight (when due), post its batch (if any), then end it when
    it has arrived. How late the post goes out is recorded (the client's lag behind its clock)."""
    if (delay := due - time.time()) > 0:
        time.sleep(delay)
    with traffic.lock:
        traffic.lag_s.append(max(time.time() - due, 0.0))
    if activate:
        _activate(client, f, traffic)
    if batch:
        _post(client, f, batch, traffic)
    if end:
        _end(client, f, traffic)


def _activate(client: Client, f: Flight, traffic: Traffic) -> None:
    code, data, _ = client.post(f"/operations/{f.id}/activate", ovn=f.ovn)
    if code == 200:
        f.state, f.ovn = data["state"], data["ovn"]
    else:
        traffic.errors.append(f"activate {f.id}: {code} {data.get('detail')}")
        f.state = "activation failed"


def _post(client: Client, f: Flight, batch: list[Any], traffic: Traffic) -> None:
    if f.state not in IN_FLIGHT:
        return
    body = {
        "reports": [
            {
                "time": _iso(s.time),
                "lon": s.lon,
                "lat": s.lat,
                "altitude_m": s.altitude_m,
                "ground_speed_mps": s.ground_speed_mps,
                "track_deg": s.track_deg,
            }
            for s in batch
        ]
    }
    code, data, dt = client.post(f"/operations/{f.id}/telemetry", body)
    with traffic.lock:
        traffic.batches += 1
        traffic.post_latency_s.append(dt)
        if code != 200:
            traffic.rejected_batches += 1
            traffic.errors.append(f"telemetry {f.id}: {code} {data.get('detail')}")
            return
        traffic.reports_posted += len(batch)
        traffic.pad_reports_posted += sum(s.time < f.departure for s in batch)
    before, after = f.state, data["state"]
    f.state, f.ovn = after, data.get("ovn", f.ovn)
    t_end = batch[-1].time
    f.states.append((t_end, after))
    if after != before:
        f.change_latency_s.append(dt)
    if after in ("Nonconforming", "Contingent") and before == "Activated":
        # a detection; false alarms are counted from the event history after the flight
        dev_start = f.deviation_start
        flagged = [_parse(v["time"]) for v in data.get("violations", [])]
        first = min(flagged) if flagged else t_end
        if dev_start is not None and first >= dev_start and f.detected_at is None:
            f.detected_at, f.first_flagged = t_end, first


def _end(client: Client, f: Flight, traffic: Traffic) -> None:
    if f.state not in IN_FLIGHT:
        return
    code, data, _ = client.post(f"/operations/{f.id}/end", ovn=f.ovn)
    if code == 200:
        f.ended, f.state = True, data["state"]
    else:
        traffic.errors.append(f"end {f.id}: {code} {data.get('detail')}")
