"""A metro's demand against a local service: intents at a steady rate for N minutes, on the metro map.

Run: ``python benchmarks/metro_day.py [--minutes 30] [--rate 2.78] [--workers 1] [--faults]``

Starts its own service on a throwaway database (one API process, ``--workers`` contract workers, as
``benchmarks/local_service.py`` does), loads ``scenarios/metro.geojson`` and offers intents at
``--rate`` a second for ``--minutes``: random vertiport pairs more than 3 km apart, departures 3-12
minutes ahead in a 5-minute window, cruise 18-30 m/s (``POST /operations``, each intent on its own client
thread at its offer time, up to ``--clients`` in flight; a client gives up after 120 s; a 503 is retried
after its Retry-After for up to a minute, as a client would).
Every ``--row-minutes`` (default 5) it prints a row:

* offered, posted (answered 201/202) and decided counts (cumulative);
* POST latency p50 / p95 and decision latency (created to decided, server clock, read from the service's
  database so that the benchmark's own polling does not load the API) p50 / p95 of the row;
* plan time p50 / p95 of the row: the API's own ``plan_ms`` log lines (the scheduler's whole search);
* live operations (Planned, or Accepted and not yet landed), each process's RSS and CPU share (with its
  children: a worker's BlueSky processes);
* accepted, and rejected by reason, in the row.

At the end (after waiting up to ``--drain-s`` for the last decisions) it fetches every accepted
contract and runs the independent pairwise check of all published volumes
(:mod:`app.verification.pairwise`) and a check of the volumes against the map's NFZs, in a plane of
its own. ``--faults``: a quarter of the way in, one worker is killed with SIGKILL (and restarted); half
way, the API process is killed with SIGKILL and restarted; three quarters in, PostgreSQL is restarted
(``pg_ctlcluster 15 main restart``: this drops every client of the server, so run it rarely). After each
fault it prints how long the service took to answer again; intents answered 201/202 must all be
decided. The load average is printed with every row: on a shared machine, say so with the figures.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import random
import re
import signal
import sys
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import psycopg

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.airspace_change import Plane, volume4d, volumes_meeting_zones, zones_from  # noqa: E402
from benchmarks.metro_processes import ProcStats, Service, inject  # noqa: E402

METRO = REPO / "scenarios" / "metro.geojson"
PLAN_RE = re.compile(r"plan_ms=([0-9.]+)")
POST_TIMEOUT_S = 120.0  # a client gives up on a POST after this long (an answer of 0 in the summary)
RETRY_FOR_S = 60.0  # a 503 (database unavailable) is retried after its Retry-After for up to this long


def rfc(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def parse_t(s: str) -> float:
    return datetime.fromisoformat(s.replace("Z", "+00:00")).timestamp()


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, int(math.ceil(q / 100 * len(s))) - 1))] if s else math.nan


def reason_of(text: str | None) -> str:
    """A rejection reason's category (numbers and ids dropped)."""
    t = text or "?"
    for key in ("scheduler budget", "no feasible departure", "outside its reservation corridor", "re-plan"):
        if key in t:
            return key
    return re.sub(r"[0-9a-f-]{36}|[0-9][0-9.,]*", "#", t)[:60]


class Run:
    """What the clients saw: one record per offered intent (times on the client's clock, seconds)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.ops: dict[int, dict] = {}
        self.plan_rows: list[tuple[float, list[float]]] = []  # (minute at the row's end, plan ms)

    def offer(self, http: httpx.Client, k: int, body: dict, due: float) -> None:
        rec = {"due": due, "sent": time.monotonic()}
        with self.lock:
            self.ops[k] = rec
        t0 = time.perf_counter()
        try:
            r = http.post("/operations", json=body)
            while r.status_code == 503 and time.perf_counter() - t0 < RETRY_FOR_S:  # as a client would
                rec["retries"] = rec.get("retries", 0) + 1
                time.sleep(float(r.headers.get("Retry-After", "1")))
                r = http.post("/operations", json=body)
            rec["post_s"] = time.perf_counter() - t0
            rec["back"] = time.monotonic()
            rec["http"] = r.status_code
            if r.status_code in (201, 202):
                op = r.json()
                rec.update(id=op["id"], state=op["state"], answered=time.monotonic())
                rec["arrival"] = parse_t(op["arrival"]) if op.get("arrival") else None
                if op["state"] != "Planned":
                    rec.update(decided=time.monotonic(), reason=op.get("rejection_reason"), decision_s=0.0)
        except httpx.HTTPError as exc:
            rec.update(post_s=time.perf_counter() - t0, back=time.monotonic(), http=0, error=str(exc)[:100])


def poll(conn: Any, run: Run) -> None:
    """Mark the operations no longer Planned as decided (final state, server-side latency), read from
    the service's database: the benchmark's own polling must not load the API it measures."""
    with run.lock:
        pending = {r["id"]: r for r in run.ops.values() if r.get("state") == "Planned"}
    if not pending:
        return
    rows = conn.execute(
        "SELECT id::text, state, rejection_reason, extract(epoch FROM decided_at),"
        " extract(epoch FROM created_at), extract(epoch FROM arrival)"
        " FROM operations WHERE id = ANY(%s::uuid[]) AND state <> 'Planned'",
        (list(pending),),
    ).fetchall()
    now = time.monotonic()
    with run.lock:
        for i, state, reason, decided_at, created_at, arrival in rows:
            rec = pending[i]
            rec.update(state=state, reason=reason, decided=now)
            if decided_at is not None:
                rec["decision_s"] = float(decided_at) - float(created_at)
            if arrival is not None:
                rec["arrival"] = float(arrival)


def plan_times(svc: Service, offset: int) -> tuple[list[float], int]:
    """plan_ms values (ms) logged by the API since byte ``offset`` of its log, and the new offset."""
    path = svc.logs / "api.log"
    with open(path, "rb") as f:
        f.seek(offset)
        data = f.read()
    return [float(m) for m in PLAN_RE.findall(data.decode(errors="replace"))], offset + len(data)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=2.78, help="intents offered a second")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--row-minutes", type=float, default=5.0)
    ap.add_argument("--seed", type=int, default=22)
    ap.add_argument("--drain-s", type=float, default=180.0, help="wait this long for the last decisions")
    ap.add_argument("--faults", action="store_true")
    ap.add_argument(
        "--layers", type=int, default=4, help="the service's PLANNING_ALTITUDE_LAYERS (1: one band)"
    )
    ap.add_argument("--clients", type=int, default=1024, help="POSTs in flight at most (client threads)")
    ap.add_argument("--db", default=f"uam_metro_day_{os.getpid()}")
    ap.add_argument("--keep-db", action="store_true", help="leave the database for a look afterwards")
    args = ap.parse_args()
    scenario = json.loads(METRO.read_text())
    # a SIGTERM (e.g. from `timeout`) stops the service's processes too, as Ctrl-C does
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    svc = Service(args.db, args.workers, {"PLANNING_ALTITUDE_LAYERS": str(args.layers)})
    svc.keep_db = args.keep_db
    print(f"service at {svc.base}, database {args.db}, logs {svc.logs}", flush=True)
    try:
        return drive(args, svc, scenario)
    finally:
        svc.stop()


def drive(args: argparse.Namespace, svc: Service, scenario: dict) -> int:
    http = httpx.Client(base_url=svc.base, timeout=120)
    r = http.put("/airspace", json=scenario)
    r.raise_for_status()
    vps = {
        f["properties"]["id"]: f["geometry"]["coordinates"]
        for f in scenario["features"]
        if f["properties"]["kind"] == "vertiport"
    }
    lon0 = sum(c[0] for c in vps.values()) / len(vps)
    lat0 = sum(c[1] for c in vps.values()) / len(vps)
    plane = Plane(lon0, lat0)
    xy = {k: plane.tr.transform(c[0], c[1]) for k, c in vps.items()}
    pairs = [(a, b) for a in vps for b in vps if a != b and math.dist(xy[a], xy[b]) > 3000.0]
    rng = random.Random(args.seed)
    run = Run()
    stats = ProcStats()
    n = int(args.minutes * 60 * args.rate)
    start = time.monotonic() + 2.0
    # every offer is sent at its time on its own thread (up to --clients in flight): operators are
    # independent, so a slow service makes them wait, not the ones behind them
    pool = ThreadPoolExecutor(max_workers=args.clients)
    limits = httpx.Limits(max_connections=args.clients, max_keepalive_connections=args.clients)
    shared = httpx.Client(base_url=svc.base, timeout=POST_TIMEOUT_S, limits=limits)
    faults = (
        [(0.25, "worker"), (0.5, "api"), (0.75, "postgres")] if args.faults else []
    )  # (fraction of the run, what)
    fault_log: list[str] = []
    row_s = args.row_minutes * 60.0
    next_row, row_no, log_off = start + row_s, 0, 0
    last_row_t = start
    print(
        f"metro day: {n} intents at {args.rate:g}/s for {args.minutes:g} min, 1 API + {args.workers} "
        f"worker(s), {len(vps)} vertiports, {args.layers} altitude layer(s)"
        f"{', faults' if args.faults else ''}",
        flush=True,
    )
    head = (
        f"{'min':>5} {'offered':>7} {'posted':>6} {'decided':>7} {'POST p50/p95 ms':>15} "
        f"{'decide p50/p95 s':>16} {'plan p50/p95 ms':>15} {'live':>5} {'load':>5}  processes (RSS MB, CPU %)"
        "  accepted / rejected by reason"
    )
    print(head, flush=True)
    k = 0
    done_offering = False
    stop = threading.Event()

    def poller() -> None:  # its own thread: a slow API must not delay the offers
        while not stop.is_set():
            with contextlib.suppress(psycopg.Error), psycopg.connect(svc.url, autocommit=True) as conn:
                while not stop.is_set():
                    poll(conn, run)
                    stop.wait(3.0)
            stop.wait(1.0)  # the database restarted (--faults): connect again

    polling = threading.Thread(target=poller, daemon=True)
    polling.start()
    while True:
        now = time.monotonic()
        while k < n and start + k / args.rate <= now:
            a, b = rng.choice(pairs)
            dep = time.time() + rng.uniform(180.0, 720.0)
            body = {
                "origin": a,
                "destination": b,
                "earliest_departure": rfc(dep),
                "latest_departure": rfc(dep + 300.0),
                "cruise_speed_mps": round(rng.uniform(18.0, 30.0), 2),
            }
            pool.submit(run.offer, shared, k, body, start + k / args.rate)
            k += 1
        if faults and now - start >= faults[0][0] * args.minutes * 60:
            _, what = faults.pop(0)
            fault_log.append(inject(svc, what))
            print(f"  fault: {fault_log[-1]}", flush=True)
        if now >= next_row or (k >= n and not done_offering):
            if k >= n:
                done_offering = True
            plans, log_off = plan_times(svc, log_off)
            run.plan_rows.append(((now - start) / 60.0, plans))
            row_no += 1
            print(row(run, svc, stats, plans, last_row_t, now, start), flush=True)
            last_row_t = now
            next_row += row_s
            if done_offering:
                break
        time.sleep(0.02)
    pool.shutdown(wait=True)
    deadline = time.monotonic() + args.drain_s
    while time.monotonic() < deadline:
        with run.lock:
            if not any(r.get("state") == "Planned" for r in run.ops.values()):
                break
        time.sleep(2.0)
    stop.set()
    polling.join(timeout=130)
    with contextlib.suppress(psycopg.Error), psycopg.connect(svc.url, autocommit=True) as conn:
        poll(conn, run)
    plans, log_off = plan_times(svc, log_off)
    print(row(run, svc, stats, plans, last_row_t, time.monotonic(), start) + "  (drain)", flush=True)
    return summary(args, http, run, scenario, plane, fault_log)


def row(
    run: Run, svc: Service, stats: ProcStats, plans: list[float], t0: float, t1: float, start: float
) -> str:
    with run.lock:
        ops = list(run.ops.values())
    posted = [r for r in ops if r.get("http") in (201, 202)]
    decided = [r for r in posted if r.get("state") not in (None, "Planned")]
    post = [1000 * r["post_s"] for r in ops if "post_s" in r and t0 <= r["back"] < t1]  # answered in the row
    dec = [r["decision_s"] for r in decided if "decision_s" in r and t0 <= r["decided"] < t1]
    now = time.time()
    live = sum(
        1
        for r in posted
        if r.get("state") == "Planned" or (r.get("state") == "Accepted" and (r.get("arrival") or 0) > now)
    )
    samples = {name: stats.sample(p.pid) for name, p in svc.procs.items()}
    procs = " ".join(f"{name} {rss:.0f}/{cpu:.0f}" for name, (rss, cpu) in samples.items())
    outcome = Counter(
        r["state"] if r["state"] != "Rejected" else f"R:{reason_of(r.get('reason'))}"
        for r in decided
        if t0 <= r["decided"] < t1
    )
    errors = sum(1 for r in ops if r.get("http") not in (None, 201, 202) and t0 <= r["back"] < t1)
    if errors:
        outcome["HTTP errors"] = errors
    return (
        f"{(t1 - start) / 60:5.1f} {len(ops):7d} {len(posted):6d} {len(decided):7d} "
        f"{pct(post, 50):7.0f}/{pct(post, 95):<7.0f} {pct(dec, 50):8.1f}/{pct(dec, 95):<7.1f} "
        f"{pct(plans, 50):7.1f}/{pct(plans, 95):<7.1f} {live:5d} {os.getloadavg()[0]:5.1f}  {procs}  "
        + ", ".join(f"{k} {v}" for k, v in sorted(outcome.items()))
    )


def plan_windows(rows: list[tuple[float, list[float]]], minutes: float) -> str:
    """Plan-time p50 / p95 (ms) of the last 10 minutes of offering and of minutes 10-20, from the rows
    (each row's plans counted at its end minute), and the ratio of the two p95s (target <= 1.2)."""
    last = [p for m, ps in rows if minutes - 10.0 < m <= minutes + 0.05 for p in ps]
    mid = [p for m, ps in rows if 10.0 < m <= 20.05 for p in ps]
    if not last or not mid or minutes < 20.0:
        head = "  plan time, last 10 min:"
        return f"{head} p50 {pct(last, 50):.1f} ms, p95 {pct(last, 95):.1f} ms (n {len(last)})"
    ratio = pct(last, 95) / pct(mid, 95)
    return (
        f"  plan time, last 10 min: p50 {pct(last, 50):.1f} ms, p95 {pct(last, 95):.1f} ms (n {len(last)}; "
        f"targets 50 / 250 ms); minutes 10-20: p50 {pct(mid, 50):.1f}, p95 {pct(mid, 95):.1f} ms "
        f"(n {len(mid)}); p95 last / 10-20: {ratio:.2f}x (target <= 1.2x)"
    )


def summary(
    args: argparse.Namespace, http: httpx.Client, run: Run, scenario: dict, plane: Plane, faults: list[str]
) -> int:
    from app.verification.pairwise import find_conflicts

    ops = list(run.ops.values())
    posted = [r for r in ops if r.get("http") in (201, 202)]
    states = Counter(r.get("state") for r in posted)
    late = [r["sent"] - r["due"] for r in ops]
    accepted = [r["id"] for r in posted if r.get("state") == "Accepted"]
    contracts = {}
    for i in accepted:
        rr = http.get(f"/operations/{i}/contract")
        if rr.status_code == 200:
            contracts[i] = rr.json()["features"]
    conflicts = find_conflicts({i: [volume4d(f) for f in feats] for i, feats in contracts.items()})
    nfz_hits = volumes_meeting_zones(contracts, zones_from(scenario, [], plane), plane)
    rejected = Counter(reason_of(r.get("reason")) for r in posted if r.get("state") == "Rejected")
    post = [1000 * r["post_s"] for r in ops if "post_s" in r]
    dec = [r["decision_s"] for r in posted if "decision_s" in r]
    print()
    print(
        f"Metro day, {args.minutes:g} min at {args.rate:g}/s, {args.workers} worker(s), "
        f"{args.layers} altitude layer(s), "
        f"load average {os.getloadavg()[0]:.1f} (shared 2-core machine)"
    )
    print(f"  offered {len(ops)}, answered 201/202 {len(posted)}, other answers {len(ops) - len(posted)}")
    print(f"  sent late by p95 {pct(late, 95):.2f} s, max {max(late, default=0):.2f} s")
    retried = [r for r in ops if r.get("retries")]
    print(
        f"  POSTs answered 503 and retried (after Retry-After, for up to {RETRY_FOR_S:g} s): {len(retried)}, "
        f"{sum(1 for r in retried if r.get('http') in (201, 202))} of them then answered 201/202"
    )
    other = Counter(r.get("http") for r in ops if r.get("http") not in (201, 202))
    if other:
        print(f"  other answers by status (0: no answer): {dict(other)}")
    print(f"  states: {dict(states)}; still Planned (undecided) {states.get('Planned', 0)}")
    print(
        f"  POST p50 {pct(post, 50):.0f} ms, p95 {pct(post, 95):.0f} ms; "
        f"decision p50 {pct(dec, 50):.1f} s, p95 {pct(dec, 95):.1f} s"
    )
    print(f"  rejected by reason: {dict(rejected)}")
    decided = sum(n for st, n in states.items() if st not in (None, "Planned"))
    corridor = rejected.get("outside its reservation corridor", 0)
    print(
        f"  corridor refusals {corridor} of {decided} decided ({100.0 * corridor / max(decided, 1):.2f} %, "
        f"target <= 0.5 %); spent scheduler budgets {rejected.get('scheduler budget', 0)}"
    )
    print(plan_windows(run.plan_rows, args.minutes))
    print(
        f"  independent check: {sum(len(v) for v in contracts.values())} published volumes of "
        f"{len(contracts)} "
        f"contracts, {len(conflicts)} conflicting pairs, {len(nfz_hits)} volumes in an NFZ"
    )
    for f in faults:
        print(f"  fault: {f}")
    return 0 if not conflicts and not nfz_hits else 1


if __name__ == "__main__":
    sys.exit(main())
