"""Live flights benchmark: accepted Monte-Carlo contracts flown in BlueSky by the flying client.

Starts its own service on a throwaway database ``uam_bench_live`` next to ``DATABASE_URL``: one API
process (uvicorn) and one worker (BlueSky Monte-Carlo contracts, janitor, outbox), the DC airspace,
and a loopback peer USS subscribed to the whole airspace (so every state change of a published intent
enqueues an outbox notification in its transaction, which the worker delivers to the peer).

It submits ``--nominal + --lateral + --speed`` intents departing a few minutes ahead, waits until the
worker has decided them all, and flies the accepted ones with the flying client
(:mod:`app.cli.fly`: 30-m take-off disc, cruise +- 1 m/s, schedule keeping, telemetry over HTTP) in
scaled time (``--speedup``; the server then allows reports ahead of its clock and activation a day
early). ``--lateral`` of them are steered ``--by`` metres off their route for 30 s, ``--speed`` of them
fly cruise + ``--fault`` m/s without schedule keeping for 40 s (beyond twice the along-track tolerance).

Every flight flies with the client's defaults (its activation lead: each flight is Activated and
reports from its pad that long before its departure). False alarms are counted from each operation's
event history (``GET /operations/{id}/events``, which holds the janitor's state changes too), from
the activation on, not from the telemetry answers, and printed by phase: on the pad (before the
departure, or not departed) and in the air. The janitor watches wall-clock silence while the reports
run ``--speedup`` times faster, so the service's ``CONFORMANCE_MAX_GAP_S`` is its default divided by
the speedup: a flight silent on its pad for the lead is as late, in wall seconds, as in real time.

Targets (issues 12 and 26), printed:
* 0 false Nonconforming over >= 100 contracts flown nominally, from their activation;
* 100 % of the injected deviations detected;
* p95 <= 1 s from posting the batch to the answer with the state change (committed with its outbox
  notifications); the notifications the peer received are counted too.

    python benchmarks/live_flights.py [--nominal 100] [--lateral 10] [--speed 10] [--speedup 4]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import subprocess
import sys
import threading
import time
import uuid
from argparse import Namespace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import httpx
import psycopg
from psycopg import sql

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run from a checkout without installing
DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
DB = "uam_bench_live"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def setup_db(admin_url: str, db: str = DB) -> str:
    from app.adapters.db.migrate import upgrade_to_head
    from app.settings import DatabaseSettings

    base = admin_url.rpartition("/")[0]
    with psycopg.connect(f"{base}/postgres", autocommit=True) as conn:
        conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(db)))
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(db)))
    url = f"{base}/{db}"
    upgrade_to_head(DatabaseSettings(url=url).sqlalchemy_url)
    return url


class Peer:
    """A loopback USS that accepts F3548 notifications and counts them per intent and state."""

    def __init__(self) -> None:
        self.received: list[tuple[str, str | None]] = []
        peer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802
                body = json.loads(self.rfile.read(int(self.headers.get("content-length", 0))) or b"{}")
                oi = body.get("operational_intent") or {}
                peer.received.append(
                    (body.get("operational_intent_id"), (oi.get("reference") or {}).get("state"))
                )
                self.send_response(204)
                self.end_headers()

            def log_message(self, *args: object) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", free_port()), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nominal", type=int, default=100)
    ap.add_argument("--lateral", type=int, default=10)
    ap.add_argument("--speed", type=int, default=10)
    ap.add_argument("--by", type=float, default=80.0, help="lateral deviation, metres")
    ap.add_argument("--fault", type=float, default=4.0, help="speed fault, m/s over cruise")
    ap.add_argument("--speedup", type=float, default=4.0)
    ap.add_argument("--lead-s", type=float, default=1500.0, help="first departure this long after now")
    ap.add_argument("--spread-s", type=float, default=300.0, help="departures spread over this long")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--db", default=DB, help="the throwaway database's name (dropped and re-created)")
    ap.add_argument("--workers", type=int, default=1, help="worker processes fitting the contracts")
    ap.add_argument(
        "--pads",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="schedule vertiport pads (PLANNING_PADS); --no-pads measures conformance at more departures",
    )
    ap.add_argument(
        "--aircraft", type=int, default=None, help="Monte-Carlo fleet per contract (service default)"
    )
    ap.add_argument(
        "--initial-radius-m",
        type=float,
        default=None,
        help="the contracts' take-off disc (service default: 30)",
    )
    args = ap.parse_args()

    from app.domain.volume4d import Volume4D, f3548_time
    from app.settings import ConformanceSettings

    load_at_start = " ".join(f"{x:.2f}" for x in os.getloadavg())
    url = setup_db(os.environ.get("DATABASE_URL", "postgresql://postgres@127.0.0.1:5432/uam"), args.db)
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    peer = Peer()
    env = {
        **os.environ,
        "DATABASE_URL": url,
        "PYTHONPATH": str(REPO),
        "AUTH_MODE": "none",
        "USS_BASE_URL": base,
        "USS_NOTIFY_BASE_DELAY_S": "0.2",
        "CONFORMANCE_MAX_FUTURE_S": "86400",
        "CONFORMANCE_ACTIVATE_BEFORE_S": "86400",
        # the janitor's clock is the wall's, the reports' the simulation's (speedup x faster)
        "CONFORMANCE_MAX_GAP_S": str(ConformanceSettings().max_gap_s / args.speedup),
        "WORKER_CONTRACT_TIMEOUT_S": "7200",  # one worker fits all the contracts in turn
        "DATABASE_POOL_SIZE": os.environ.get("DATABASE_POOL_SIZE", "6"),  # the server is shared
        "PLANNING_PADS": "true" if args.pads else "false",
    }
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "app", "serve", "--port", str(port), "--log-level", "warning"],
            env=env,
            cwd=REPO,
        ),
    ] + [
        subprocess.Popen([sys.executable, "-m", "app", "worker"], env=env, cwd=REPO)
        for _ in range(args.workers)
    ]
    total = args.nominal + args.lateral + args.speed
    try:
        client = httpx.Client(base_url=base, timeout=60)
        for _ in range(1500):  # up to 5 min: the API starts slowly on a loaded machine
            try:
                client.get("/healthz")
                break
            except httpx.HTTPError:
                time.sleep(0.2)
        for _ in range(60):  # the shared database may be out of connections for a while (503)
            r = client.put("/airspace", json=json.loads(DC.read_text()))
            if r.status_code != 503:
                break
            time.sleep(5)
        assert r.status_code in (200, 201), r.text
        ids = [str(k) for k in range(10)]  # the DC scenario's vertiports
        t0 = time.time() + args.lead_s
        area = Volume4D(
            outline=((-77.14, 38.80), (-76.94, 38.80), (-76.94, 38.95), (-77.14, 38.95)),
            altitude_lower=0.0,
            altitude_upper=1000.0,
            time_start=time.time(),
            time_end=t0 + 6 * 3600,
        ).to_f3548()
        r = client.put(f"/subscriptions/{uuid.uuid4()}", json={"extents": area, "uss_base_url": peer.url})
        assert r.status_code == 200, r.text
        rng = random.Random(args.seed)
        submitted = []
        t_sub = time.perf_counter()
        while len(submitted) < total:
            o, d = rng.sample(ids, 2)
            dep = t0 + rng.uniform(0, args.spread_s)
            body = {
                "origin": o,
                "destination": d,
                "earliest_departure": f3548_time(dep)["value"],
                "latest_departure": f3548_time(dep + 300)["value"],
                "cruise_speed_mps": 15,
            }
            mc = {"aircraft": args.aircraft, "initial_radius_m": args.initial_radius_m}
            if any(v is not None for v in mc.values()):
                body["monte_carlo"] = {k: v for k, v in mc.items() if v is not None}
            r = client.post("/operations", json=body)
            if r.status_code == 202:
                submitted.append(r.json()["id"])
        while True:
            ops = [client.get(f"/operations/{i}").json() for i in submitted]
            pending = sum(o["state"] == "Planned" for o in ops)
            print(f"\rcontracts: {len(ops) - pending}/{len(ops)} decided", end="", file=sys.stderr)
            if not pending:
                break
            time.sleep(5)
        print(file=sys.stderr)
        contract_s = time.perf_counter() - t_sub
        accepted = [o for o in ops if o["state"] == "Accepted"]
        rng.shuffle(accepted)
        lateral = accepted[: args.lateral]
        speed = accepted[args.lateral : args.lateral + args.speed]
        nominal = accepted[args.lateral + args.speed :]
        results = fly_sessions(
            base, args, [(nominal + lateral, "lateral", len(lateral)), (speed, "speed", len(speed))]
        )
        time.sleep(3.0)  # let the worker deliver the last notifications
        with psycopg.connect(url) as conn:
            outbox = conn.execute("SELECT count(*), count(delivered_at) FROM uss_outbox").fetchone()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        peer.server.shutdown()

    lat_run, spd_run = results
    defaults = fly_defaults()
    print(
        f"contracts: {len(ops)} submitted, {len(accepted)} accepted in {contract_s:.0f} s by {args.workers} "
        f"worker(s), Monte-Carlo fleet {args.aircraft or 'default'}; "
        f"flown at {args.speedup:g}x with schedule keeping (cruise +- 1 m/s, 30-m take-off disc), "
        f"activated {defaults.activate_lead_s:g} s before departure (the client's default); "
        f"vertiport pads {'scheduled' if args.pads else 'not scheduled (--no-pads)'}; "
        f"load average {load_at_start} at the start, {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
        "at the end (2 shared cores)"
    )
    print()
    print("| measure | lateral run | speed-fault run | target |")
    print("|---|---|---|---|")
    nominal_flights = lat_run["flights"] - lat_run["deviated"] + spd_run["flights"] - spd_run["deviated"]
    rows = [
        (
            "flights (deviated)",
            f"{lat_run['flights']} ({lat_run['deviated']})",
            f"{spd_run['flights']} ({spd_run['deviated']})",
            "",
        ),
        ("nominal flights in all", nominal_flights, "", ">= 100"),
        (
            "false Nonconforming from activation (events)",
            lat_run["false_alarms"],
            spd_run["false_alarms"],
            "0",
        ),
        ("... on the pad", lat_run["false_alarms_pad"], spd_run["false_alarms_pad"], "0"),
        ("... in the air", lat_run["false_alarms_air"], spd_run["false_alarms_air"], "0"),
        (
            "Nonconforming events of nominal flights",
            lat_run["nonconforming_events_nominal"],
            spd_run["nonconforming_events_nominal"],
            "0",
        ),
        (
            "deviations detected",
            f"{lat_run['detected']}/{lat_run['deviated']}",
            f"{spd_run['detected']}/{spd_run['deviated']}",
            "100 %",
        ),
        (
            "deviation start -> first flagged report p50 / max (sim s)",
            f"{lat_run['detection_delay_p50_s']} / {lat_run['detection_delay_max_s']}",
            f"{spd_run['detection_delay_p50_s']} / {spd_run['detection_delay_max_s']}",
            "",
        ),
        (
            "post -> state change answer p95 / max (ms)",
            f"{lat_run['state_change_p95_ms']} / {lat_run['state_change_max_ms']}",
            f"{spd_run['state_change_p95_ms']} / {spd_run['state_change_max_ms']}",
            "p95 <= 1000",
        ),
        (
            "reports posted, on the pad (batches rejected)",
            f"{lat_run['reports_posted']}, {lat_run['pad_reports_posted']} ({lat_run['rejected_batches']})",
            f"{spd_run['reports_posted']}, {spd_run['pad_reports_posted']} ({spd_run['rejected_batches']})",
            "",
        ),
        ("batch post p95 (ms)", lat_run["post_p95_ms"], spd_run["post_p95_ms"], ""),
        ("ended on arrival", lat_run["ended"], spd_run["ended"], ""),
    ]
    for row in rows:
        print("| " + " | ".join(str(x) for x in row) + " |")
    print()
    states = {}
    for _, s in peer.received:
        states[s or "deleted"] = states.get(s or "deleted", 0) + 1
    print(f"outbox: {outbox[0]} notifications enqueued, {outbox[1]} delivered; the peer received {states}")
    for run in results:
        for r in run.get("false_alarm_reasons", []):
            print(f"false alarm: {r}")
        for e in run["errors"]:
            print(f"error: {e}")
    return 0


def fly_defaults() -> Namespace:
    """The flying client's defaults, as ``python -m app fly`` parses them."""
    from app.cli.fly import register

    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    return parser.parse_args(["fly"])


def fly_sessions(base: str, args: argparse.Namespace, sessions: list) -> list[dict]:
    """Run the flying client's sessions side by side (one BlueSky process each)."""
    from app.cli.fly import Client, fly

    out: list[dict] = [{} for _ in sessions]

    def run(k: int, ops: list, kind: str, n: int) -> None:
        a = fly_defaults()  # the client's defaults (its activation lead among them), then the run's own
        a.deviate = n
        a.by = args.by
        a.speed_fault = args.fault if kind == "speed" else None
        a.deviate_at = 40.0
        a.deviate_for = 30.0 if kind == "lateral" else 40.0
        a.speedup = args.speedup
        a.batch_s = max(1, int(round(args.speedup)))
        a.seed = args.seed + k
        a.quiet = k > 0
        # fly picks the n deviated ones at random among the session's operations
        out[k] = fly(Client(base, None, 8), ops, a).to_dict()

    threads = [threading.Thread(target=run, args=(k, *s)) for k, s in enumerate(sessions) if s[0]]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    empty = {"flights": 0, "deviated": 0, "false_alarms": 0, "false_alarms_pad": 0, "false_alarms_air": 0}
    return [o or {**empty, "nonconforming_events_nominal": 0, "detected": 0, "errors": []} for o in out]


if __name__ == "__main__":
    raise SystemExit(main())
