"""Telemetry ingest benchmark: reports/s and batch latency of POST /operations/{id}/telemetry over HTTP.

Starts its own uvicorn (``python -m app serve``, one process) on a throwaway database
``uam_bench_telemetry`` next to ``DATABASE_URL``, loads the DC airspace, and prepares ``--operations``
Activated operations: each planned by the service's own ``submit_operation`` and accepted with a
contract made of its reservation corridors (no Monte-Carlo, as in ``benchmarks/service_load.py``),
then activated through the lifecycle use case. Their nominal positions (along the route at cruise
speed, 1 Hz) are posted in batches of ``--batch`` reports by ``--clients`` concurrent HTTP clients:
every batch is checked by the conformance monitor and stored in one transaction. First paced at
``--rate`` batches/s (open loop: 50 batches of 100 = 5,000 reports/s, 1 Hz from 5,000 aircraft), then
as fast as the clients go. The paced throughput is counted from the first batch's due time to the last
answer, so it cannot exceed the offered rate: it shows whether the server keeps up; the unpaced phase
shows its capacity. The API process's CPU a batch (from /proc) is printed as the contention-free cost.

Targets (issue 12): >= 5,000 reports/s on one API process in batches of 100, p95 <= 50 ms a batch.
Also printed: batches whose answer was not Activated (the nominal positions conform), a retried batch
(stored 0 the second time), and a kill -9 of the API mid-load: afterwards every batch is stored whole
or not at all (counted per batch in the database).

The reports run ahead of the wall clock (whole flights are posted in seconds), so the server runs with
``CONFORMANCE_MAX_FUTURE_S`` of a day and the gap monitor off (no worker runs).

    python benchmarks/telemetry_ingest.py [--operations 150] [--cruise 7.5] [--batch 100] [--clients 4]
        [--rate 50] [--metrics on|off|both]

``--metrics both`` measures the instrumentation's overhead instead (issue 25, target: at most 5 %
lower throughput with metrics on): two API processes on the same database, one with
``METRICS_ENABLED=true`` and one with ``false``, each warmed up, take turns (on, off, on, off, ...)
posting equal shares of the batches as fast as the clients go; throughput and p95 per setting.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import httpx
import numpy as np
import psycopg
from psycopg import sql

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run from a checkout without installing
DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
DB = os.environ.get("BENCH_DB", "uam_bench_telemetry")  # a name of your own on a shared server


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))]


def iso(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat().replace("+00:00", "Z")


def setup_db(admin_url: str) -> str:
    from app.adapters.db.migrate import upgrade_to_head
    from app.settings import DatabaseSettings

    base = admin_url.rpartition("/")[0]
    with psycopg.connect(f"{base}/postgres", autocommit=True) as conn:
        conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(DB)))
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(DB)))
    url = f"{base}/{DB}"
    upgrade_to_head(DatabaseSettings(url=url).sqlalchemy_url)
    return url


def prepare(ctx, n: int, ids: list[str], cruise_mps: float) -> list:
    """``n`` Activated operations with corridor contracts, departing in 30 s, at ``cruise_mps``."""
    import random

    from app.domain.volumes import OperationalVolume
    from app.services.conversions import contract_records
    from app.services.operations import lifecycle
    from app.services.operations.submit import submit_operation
    from app.services.records.operations import Endpoint, Intent, OperationState, VolumeKind

    rng = random.Random(3)
    out = []
    while len(out) < n:
        o, d = rng.sample(ids, 2)
        t0 = time.time() + 30.0
        op = submit_operation(
            ctx,
            Intent(
                origin=Endpoint(vertiport=o),
                destination=Endpoint(vertiport=d),
                earliest_departure=t0,
                latest_departure=t0 + 300.0,
                cruise_speed_mps=cruise_mps,
            ),
        )
        if op.state is not OperationState.PLANNED:
            continue
        with ctx.locked() as uow:
            frame = ctx.view.base_airspace.frame
            res = uow.volumes.of(op.id, VolumeKind.RESERVATION)
            ovs = tuple(
                OperationalVolume(
                    r.time_start,
                    r.time_end,
                    frame.geometry_to_local(r.footprint),
                    r.altitude_lower_m,
                    r.altitude_upper_m,
                )
                for r in res
            )
            from app.domain.volumes import Contract

            op = uow.operations.get(op.id, for_update=True)
            accepted = lifecycle.accept_operation(
                uow, op, contract_records(op.id, Contract(ovs), frame), uow.next_seq(), ctx.settings.uss
            )
        out.append(lifecycle.activate(ctx, accepted.id, None, accepted.ovn))
    return out


def nominal_batches(op, batch: int) -> list[tuple[str, dict]]:
    """The operation's nominal 1-Hz positions (route at its scheduled speed, mid-band), cut into batches."""
    r = op.route
    wp = np.asarray(r.waypoints_wgs84, dtype=float)
    eta = np.asarray(r.eta, dtype=float)
    ts = np.arange(np.ceil(eta[0]), np.floor(eta[-1]) + 1.0)
    lon, lat = np.interp(ts, eta, wp[:, 0]), np.interp(ts, eta, wp[:, 1])
    alt = (op.altitude_lower_m + op.altitude_upper_m) / 2.0
    gs = op.cruise_speed_mps
    reports = [
        {"time": iso(t), "lon": float(x), "lat": float(y), "altitude_m": alt, "ground_speed_mps": gs}
        for t, x, y in zip(ts, lon, lat, strict=True)
    ]
    return [
        (str(op.id), {"reports": reports[k : k + batch]}) for k in range(0, len(reports) - batch + 1, batch)
    ]


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds a process has used so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_server(url: str, port: int, metrics: bool = True) -> subprocess.Popen:
    env = {
        **os.environ,
        "DATABASE_URL": url,
        "PYTHONPATH": str(REPO),
        "AUTH_MODE": "none",
        "CONFORMANCE_MAX_FUTURE_S": "86400",
        "CONFORMANCE_MAX_GAP_S": "86400",
        "METRICS_ENABLED": "true" if metrics else "false",
    }
    server = subprocess.Popen(
        [sys.executable, "-m", "app", "serve", "--port", str(port), "--log-level", "warning"],
        env=env,
        cwd=REPO,
    )
    base = f"http://127.0.0.1:{port}"
    for _ in range(300):
        if server.poll() is not None:
            raise SystemExit("the API server exited (port in use?)")
        try:
            httpx.get(f"{base}/healthz", timeout=1)
            return server
        except httpx.HTTPError:
            time.sleep(0.2)
    raise SystemExit("the API server did not start")


def post_all(
    base: str,
    batches: list[tuple[str, dict]],
    clients: int,
    stop: threading.Event | None = None,
    rate: float | None = None,
):
    """POST every batch with ``clients`` threads, as fast as they go or paced at ``rate`` batches/s
    (open loop: batch k is due at start + k / rate); returns (latencies s, states, errors, wall s).

    Bodies are JSON-encoded before the clock starts, so the client's own CPU (which shares the
    machine with the server) is the HTTP round trip only. The wall runs from the first batch's due
    time (or the start) to the last answer."""
    work: queue.Queue = queue.Queue()
    for k, (op_id, body) in enumerate(batches):
        work.put((k, (op_id, json.dumps(body).encode())))
    headers = {"content-type": "application/json"}
    lat: list[float] = []
    states: dict[str, int] = {}
    errors: list[str] = []
    mutex = threading.Lock()
    t_start = time.perf_counter() + 0.2

    def run() -> None:
        with httpx.Client(base_url=base, timeout=30) as client:
            while not (stop is not None and stop.is_set()):
                try:
                    k, (op_id, body) = work.get_nowait()
                except queue.Empty:
                    return
                if rate:
                    due = t_start + k / rate
                    if (wait := due - time.perf_counter()) > 0:
                        time.sleep(wait)
                t = time.perf_counter()
                try:
                    r = client.post(f"/operations/{op_id}/telemetry", content=body, headers=headers)
                except httpx.HTTPError as exc:
                    with mutex:
                        errors.append(type(exc).__name__)
                    continue
                dt = time.perf_counter() - t
                with mutex:
                    lat.append(dt)
                    if r.status_code == 200:
                        s = r.json()["state"]
                        states[s] = states.get(s, 0) + 1
                    else:
                        errors.append(f"{r.status_code} {r.text[:120]}")

    threads = [threading.Thread(target=run) for _ in range(clients)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return lat, states, errors, time.perf_counter() - t_start


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--operations", type=int, default=150)
    ap.add_argument(
        "--cruise", type=float, default=7.5, help="m/s: slower flights give more 1-Hz batches an operation"
    )
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--clients", type=int, default=4)
    ap.add_argument("--rate", type=float, default=50.0, help="paced phase: batches per second")
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument(
        "--metrics", choices=["on", "off", "both"], default="on", help="both: the metrics' overhead"
    )
    ap.add_argument("--rounds", type=int, default=6, help="--metrics both: turns (alternating on/off)")
    args = ap.parse_args()

    from app.bootstrap import build
    from app.services.airspace.importing import import_airspace
    from app.settings import ConformanceSettings, DatabaseSettings, Settings

    url = setup_db(os.environ.get("DATABASE_URL", "postgresql://postgres@127.0.0.1:5432/uam"))
    container = build(
        Settings(database=DatabaseSettings(url=url), conformance=ConformanceSettings(max_future_s=86400))
    )
    _, airspace = import_airspace(container.ctx, json.loads(DC.read_text()))
    t = time.perf_counter()
    ops = prepare(container.ctx, args.operations, sorted(airspace.vertiports), args.cruise)
    prep_s = time.perf_counter() - t
    batches = [b for op in ops for b in nominal_batches(op, args.batch)]
    # interleave operations, as 1-Hz traffic from many aircraft would arrive
    batches.sort(key=lambda b: (b[1]["reports"][0]["time"], b[0]))
    if not args.port:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            args.port = sock.getsockname()[1]
    base = f"http://127.0.0.1:{args.port}"
    # the client's own heap (the container, every batch) out of its collector's reach: a full
    # collection of it would stall the client threads and count as server latency
    gc.collect()
    gc.freeze()
    if args.metrics == "both":
        overhead(url, batches, args)
        container.close()
        return 0
    server = start_server(url, args.port, metrics=args.metrics == "on")
    try:
        # warm-up: one batch of every operation (the server reads each contract once, then caches it)
        firsts: dict[str, int] = {}
        for k, (op_id, _) in enumerate(batches):
            firsts.setdefault(op_id, k)
        warm = [batches[k] for k in firsts.values()]
        rest = [b for k, b in enumerate(batches) if k not in set(firsts.values())]
        post_all(base, warm, args.clients)
        # 60 % paced, 25 % as fast as the clients go, the last 15 % for the kill -9
        a, b = int(0.60 * len(rest)), int(0.85 * len(rest))
        paced, flat, killed = rest[:a], rest[a:b], rest[b:]
        # open loop at the target rate (1 Hz from rate x batch aircraft), then as fast as it goes
        cpu0 = cpu_seconds(server.pid)
        p_lat, p_states, p_errors, p_wall = post_all(base, paced, max(args.clients, 8), rate=args.rate)
        p_cpu = cpu_seconds(server.pid) - cpu0
        lat, states, errors, wall = post_all(base, flat, args.clients)
        n_paced = sum(len(b[1]["reports"]) for b in paced)
        n_reports = sum(len(b[1]["reports"]) for b in flat)
        # a retried batch is stored once
        with httpx.Client(base_url=base, timeout=30) as c:
            again = [
                c.post(f"/operations/{op_id}/telemetry", json=body).json()["stored"] for op_id, body in warm
            ]
        # kill -9 mid-load: every batch whole or absent afterwards
        stop = threading.Event()
        poster = threading.Thread(target=post_all, args=(base, killed, args.clients, stop))
        poster.start()
        time.sleep(min(3.0, max(0.5, wall / 4)))
        server.send_signal(signal.SIGKILL)
        server.wait()
        stop.set()
        poster.join()
    finally:
        if server.poll() is None:
            server.kill()
    with psycopg.connect(url) as conn:
        rows = conn.execute("SELECT operation_id, time FROM telemetry ORDER BY operation_id, time").fetchall()
    stored = {(str(op_id), ts.timestamp()) for op_id, ts in rows}
    whole = partial = absent = 0
    for op_id, body in killed:
        have = sum(
            (op_id, datetime.fromisoformat(r["time"].replace("Z", "+00:00")).timestamp()) in stored
            for r in body["reports"]
        )
        if have == len(body["reports"]):
            whole += 1
        elif have == 0:
            absent += 1
        else:
            partial += 1
    container.close()

    print(
        f"operations: {len(ops)} Activated at {args.cruise:g} m/s (prepared in {prep_s:.1f} s); batch "
        f"{args.batch} reports; paced phase {max(args.clients, 8)} HTTP client threads, unpaced "
        f"{args.clients}; one API process (uvicorn, uvloop + httptools)"
    )
    print()
    print("| measure | value | target |")
    print("|---|---|---|")
    print(f"| paced at {args.rate:g} batches/s: batches | {len(p_lat)} ({n_paced} reports) | |")
    print(
        f"| paced: offered / achieved throughput | {args.rate * args.batch:,.0f} / {n_paced / p_wall:,.0f} "
        "reports/s | >= 5,000 |"
    )
    print(f"| paced: API process CPU a batch | {1000 * p_cpu / max(1, len(paced)):.1f} ms | |")
    print(
        f"| paced: batch latency p50 / p95 / max | {1000 * pct(p_lat, 50):.1f} / "
        f"{1000 * pct(p_lat, 95):.1f} / {1000 * max(p_lat):.1f} ms | p95 <= 50 ms |"
    )
    print(f"| as fast as {args.clients} clients go: batches | {len(lat)} ({n_reports} reports) | |")
    print(f"| unpaced: throughput | {n_reports / wall:,.0f} reports/s | |")
    print(
        f"| unpaced: batch latency p50 / p95 | {1000 * pct(lat, 50):.1f} / {1000 * pct(lat, 95):.1f} ms | |"
    )
    all_states = {k: p_states.get(k, 0) + states.get(k, 0) for k in {*p_states, *states}}
    print(f"| answers by state | {all_states} | all Activated |")
    print(f"| errors | {len(errors) + len(p_errors)} {(p_errors + errors)[:3]} | 0 |")
    print(f"| retried batches stored again | {sum(again)} of {len(again)} batches | 0 |")
    print(
        f"| kill -9 mid-load: batches whole / absent / partial | {whole} / {absent} / {partial} | partial 0 |"
    )
    return 0


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def overhead(url: str, batches: list[tuple[str, dict]], args: argparse.Namespace) -> None:
    """Metrics on vs off side by side: two servers, alternating turns on disjoint equal shares."""
    ports = {True: _free_port(), False: _free_port()}
    servers = {on: start_server(url, port, on) for on, port in ports.items()}
    bases = {on: f"http://127.0.0.1:{port}" for on, port in ports.items()}
    firsts: dict[str, int] = {}
    for k, (op_id, _) in enumerate(batches):
        firsts.setdefault(op_id, k)
    warm = [batches[k] for k in firsts.values()]
    rest = [b for k, b in enumerate(batches) if k not in set(firsts.values())]
    lat: dict[bool, list[float]] = {True: [], False: []}
    wall = {True: 0.0, False: 0.0}
    reports = {True: 0, False: 0}
    turns: dict[bool, list[float]] = {True: [], False: []}  # each turn's reports/s: the noise
    errors: list[str] = []
    load0 = os.getloadavg()
    try:
        for on in (True, False):  # each server reads every contract once (a retried batch: stored 0)
            post_all(bases[on], warm, args.clients)
        share = len(rest) // (2 * args.rounds)
        for turn in range(2 * args.rounds):
            on = (True, False, False, True)[turn % 4]  # ABBA: a drift of the machine cancels out
            part = rest[turn * share : (turn + 1) * share]
            t_lat, _, t_err, t_wall = post_all(bases[on], part, args.clients)
            lat[on] += t_lat
            wall[on] += t_wall
            n = sum(len(b[1]["reports"]) for b in part)
            reports[on] += n
            turns[on].append(n / t_wall)
            errors += t_err
    finally:
        for s in servers.values():
            s.terminate()
            s.wait(timeout=20)
    rate = {on: reports[on] / wall[on] for on in (True, False)}
    print(
        f"metrics overhead: {args.operations} Activated operations, batches of {args.batch}, "
        f"{args.clients} clients, {2 * args.rounds} alternating turns of {share} batches; one API "
        f"process per setting; load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f} "
        f"(a shared 2-core machine)"
    )
    print()
    print("| metrics | reports | throughput | batch p50 / p95 |")
    print("|---|---|---|---|")
    for on in (True, False):
        print(
            f"| {'on' if on else 'off'} | {reports[on]} | {rate[on]:,.0f} reports/s | "
            f"{1000 * pct(lat[on], 50):.1f} / {1000 * pct(lat[on], 95):.1f} ms |"
        )
    print(
        f"| throughput with metrics on vs off | {100 * (rate[True] / rate[False] - 1):+.1f} % | "
        "target >= -5 % | |"
    )
    print(f"| errors | {len(errors)} {errors[:3]} | 0 | |")
    for on in (True, False):
        print(f"turns, metrics {'on' if on else 'off'}: " + ", ".join(f"{r:,.0f}" for r in turns[on]))


if __name__ == "__main__":
    raise SystemExit(main())
