"""Metrics scrape benchmark: how long one API process takes to answer ``GET /metrics`` (issue 25).

Builds a throwaway database (``BENCH_DB``, default ``uam_bench_scrape``) next to ``DATABASE_URL``
with the DC airspace and ``--operations`` operations (one planned by the service's own
``submit_operation``, copied in SQL to the count, spread over every state), ``--queued`` of them with a
queued contract job, then starts ``python -m app serve`` and times ``--scrapes`` scrapes over HTTP,
the way Prometheus does (the database figures are read at each scrape: one grouped query). Timed
twice: straight after the bulk insert (no visibility map yet: the GROUP BY reads the whole table) and
after ``VACUUM ANALYZE`` (what autovacuum does after 1,000 inserts: an index-only scan of
``operations_state_idx``).

Target: a scrape of one API process <= 50 ms with 10,000 operations stored.

    python benchmarks/metrics_scrape.py [--operations 10000] [--queued 500] [--scrapes 100]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import httpx
import psycopg
from psycopg import sql

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run from a checkout without installing
DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
BENCH_DB = os.environ.get("BENCH_DB", "uam_bench_scrape")  # a name of your own on a shared server
STATES = ("Planned", "Accepted", "Activated", "Nonconforming", "Contingent", "Ended", "Rejected", "Cancelled")


FLOOR = "GET /healthz beside it, "


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))]


def setup_db(admin_url: str) -> str:
    from app.adapters.db.migrate import upgrade_to_head
    from app.settings import DatabaseSettings

    base = admin_url.rpartition("/")[0]
    with psycopg.connect(f"{base}/postgres", autocommit=True) as conn:
        conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(BENCH_DB)))
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(BENCH_DB)))
    url = f"{base}/{BENCH_DB}"
    upgrade_to_head(DatabaseSettings(url=url).sqlalchemy_url)
    return url


def fill(url: str, operations: int, queued: int) -> None:
    """Copy the one stored operation to ``operations`` rows over every state; queue ``queued`` jobs."""
    with psycopg.connect(url, autocommit=True) as conn:
        cols = [
            r[0]
            for r in conn.execute(
                "SELECT column_name FROM information_schema.columns WHERE table_name = 'operations' "
                "AND column_name NOT IN ('id', 'state', 'job_id') ORDER BY ordinal_position"
            )
        ]
        names = ", ".join(cols)
        conn.execute(
            f"INSERT INTO operations (id, state, {names}) "
            f"SELECT gen_random_uuid(), (%s::text[])[1 + g %% {len(STATES)}], {names} "
            "FROM (SELECT * FROM operations LIMIT 1) o, generate_series(1, %s) g",
            (list(STATES), operations - 1),
        )
        conn.execute(
            "SELECT procrastinate_defer_jobs_v1(array_agg(ROW('contracts', 'generate_contract', 0, NULL, "
            "NULL, jsonb_build_object('operation_id', id::text), NULL)::procrastinate_job_to_defer_v1)) "
            "FROM (SELECT id FROM operations WHERE state = 'Planned' LIMIT %s) q",
            (queued,),
        )
        conn.execute("ANALYZE operations")


def batch_instrumentation_cost_us(n: int = 20_000) -> float:
    """Microseconds of the metrics one telemetry batch records (the HTTP histogram, the reports)."""
    from app.adapters.metrics import PrometheusMetrics
    from app.api.observe import HTTP_SECONDS

    m = PrometheusMetrics()
    t = time.perf_counter()
    for _ in range(n):
        m.telemetry_ingested(100)
        HTTP_SECONDS.labels("POST", "/operations/{operation_id}/telemetry", "200").observe(0.01)
    return (time.perf_counter() - t) / n * 1e6


def instrumentation_cost_us(n: int = 20_000) -> float:
    """Microseconds of the metrics one POST /operations records (in-process, no I/O): the HTTP
    histogram, the lock's wait and hold, the plan's seconds and expansions, a view sync, and the
    use case found from the caller's frame."""
    from app.adapters.metrics import PrometheusMetrics
    from app.api.observe import HTTP_SECONDS
    from app.services.context import caller_use_case

    m = PrometheusMetrics()
    t = time.perf_counter()
    for _ in range(n):
        use_case = caller_use_case(0)
        m.lock_waited(use_case, 0.001)
        m.view_synced("changes", 0.001)
        m.planned(0.05, 1200, True)
        m.lock_held(use_case, 0.06)
        HTTP_SECONDS.labels("POST", "/operations", "202").observe(0.07)
    return (time.perf_counter() - t) / n * 1e6


def in_process_ms(url: str, n: int) -> list[float]:
    """Milliseconds of rendering the registry with the database figures in this process (no HTTP)."""
    from prometheus_client import REGISTRY, generate_latest

    from app.bootstrap import build
    from app.settings import DatabaseSettings, Settings

    container = build(Settings(database=DatabaseSettings(url=url)), role="api")
    out = []
    try:
        generate_latest(REGISTRY)
        for _ in range(n):
            t = time.perf_counter()
            generate_latest(REGISTRY)
            out.append((time.perf_counter() - t) * 1000)
    finally:
        container.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--operations", type=int, default=10_000)
    ap.add_argument("--queued", type=int, default=500)
    ap.add_argument("--scrapes", type=int, default=100)
    args = ap.parse_args()

    from app.bootstrap import build
    from app.services.airspace.importing import import_airspace
    from app.services.operations.submit import submit_operation
    from app.services.records.operations import Endpoint, Intent
    from app.settings import DatabaseSettings, Settings

    url = setup_db(os.environ.get("DATABASE_URL", "postgresql://postgres@127.0.0.1:5432/uam"))
    container = build(Settings(database=DatabaseSettings(url=url)), role="cli")
    try:
        _, airspace = import_airspace(container.ctx, json.loads(DC.read_text()))
        ids = sorted(airspace.vertiports)
        t0 = time.time() + 86_400
        submit_operation(
            container.ctx,
            Intent(
                origin=Endpoint(vertiport=ids[0]),
                destination=Endpoint(vertiport=ids[1]),
                earliest_departure=t0,
                latest_departure=t0 + 300,
                cruise_speed_mps=15.0,
            ),
        )
    finally:
        container.close()
    fill(url, args.operations, args.queued)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "DATABASE_URL": url, "PYTHONPATH": str(REPO), "AUTH_MODE": "none"}
    server = subprocess.Popen(
        [sys.executable, "-m", "app", "serve", "--port", str(port), "--log-level", "warning"],
        env=env,
        cwd=REPO,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    lat: dict[str, list[float]] = {}
    load0 = os.getloadavg()
    phases = ("as inserted (no visibility map yet)", "after VACUUM ANALYZE (as autovacuum leaves it)")
    try:
        with httpx.Client(base_url=base, timeout=10) as client:
            for _ in range(300):
                if server.poll() is not None:
                    raise SystemExit("the API server exited")
                try:
                    client.get("/healthz")
                    break
                except httpx.HTTPError:
                    time.sleep(0.2)
            for phase in phases:
                if phase.startswith("after"):
                    with psycopg.connect(url, autocommit=True) as conn:
                        conn.execute("VACUUM ANALYZE operations")
                text = client.get("/metrics").text  # warm-up
                lat[phase], lat[FLOOR + phase] = [], []
                for _ in range(args.scrapes):  # each scrape beside a GET /healthz: the floor right now
                    for path, key in (("/metrics", phase), ("/healthz", FLOOR + phase)):
                        t = time.perf_counter()
                        r = client.get(path)
                        lat[key].append((time.perf_counter() - t) * 1000)
                        r.raise_for_status()
    finally:
        server.terminate()
        server.wait(timeout=20)
    stored = sum(float(line.split()[-1]) for line in text.splitlines() if line.startswith("uam_operations{"))
    queue = next(line for line in text.splitlines() if line.startswith("uam_contract_queue_depth "))
    print(
        f"GET /metrics of one API process over HTTP: {stored:,.0f} operations stored ({queue}); "
        f"{len(text):,} bytes; load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f} "
        "(a shared 2-core machine)"
    )
    print(
        f"instrumentation, in-process: {instrumentation_cost_us():.1f} us a POST /operations, "
        f"{batch_instrumentation_cost_us():.1f} us a telemetry batch"
    )
    lat["the same rendered in-process (no HTTP)"] = in_process_ms(url, args.scrapes)
    print()
    print("| GET /metrics, table state | requests | p50 / p95 / max | target |")
    print("|---|---|---|---|")
    for phase, ms in lat.items():
        print(
            f"| {phase} | {len(ms)} | {statistics.median(ms):.1f} / {pct(ms, 95):.1f} / {max(ms):.1f} ms "
            f"| {'' if phase.startswith(FLOOR) else 'p95 <= 50 ms'} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
