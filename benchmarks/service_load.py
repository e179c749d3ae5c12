"""Service load benchmark: POST /operations planning latency and GET /volumes latency over HTTP.

Starts its own uvicorn (``python -m app serve``) on a throwaway database ``uam_bench`` next to
``DATABASE_URL``, loads the DC airspace, and measures, through real HTTP requests:

* ``POST /operations`` (the 202 answer: plan under the airspace lock, store, enqueue) p50/p95 with 0,
  100 and 300 accepted contracts in the airspace (target: p95 <= 300 ms at 300);
* ``GET /volumes`` (4D query, ~1 km box, 30-minute window) p95 with 10,000 stored volumes (target <= 30 ms).

To save time, the accepted contracts are NOT Monte-Carlo contracts: each is planned by the service's own
``submit_operation`` use case and then accepted with a contract made of its reservation corridors
(one OV per 60-s window), written through the service's repositories. The 10,000 volumes are topped up
with synthetic 200-m boxes over the airspace and a day. No worker runs: jobs stay queued.

    python benchmarks/service_load.py [--requests 40] [--queries 200] [--metrics on|off|both]

``--metrics both`` runs two API processes on the same database, one with ``METRICS_ENABLED=true`` and
one with ``false``, and sends the POSTs of each level to them in turn (on, off, off, on, ...): the
instrumentation's overhead side by side (issue 25, target: POST p95 at most 5 % higher with metrics on).
``BENCH_DB`` names the throwaway database (default ``uam_bench``).
"""

from __future__ import annotations

import argparse
import os
import random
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
T0 = float(int(time.time() // 3600) * 3600 + 2 * 86400)  # departures from two days ahead (POSIX s)
DAY = 86_400.0
BENCH_DB = os.environ.get("BENCH_DB", "uam_bench")  # a name of your own on a shared server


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


def accept_with_corridor_contract(ctx, op) -> None:
    """Accept a Planned operation with a contract made of its reservation corridors (no simulation)."""
    from app.domain.volumes import Contract, OperationalVolume
    from app.services.conversions import contract_records
    from app.services.operations.lifecycle import accept_operation
    from app.services.records.operations import VolumeKind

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
        records = contract_records(op.id, Contract(ovs), frame)
        accept_operation(uow, op, records, uow.next_seq(), ctx.settings.uss)


def intent_body(rng: random.Random, ids: list[str]) -> dict:
    from app.domain.airspace import format_time

    o, d = rng.sample(ids, 2)
    t = T0 + rng.uniform(0, DAY)
    return {
        "origin": o,
        "destination": d,
        "earliest_departure": format_time(t),
        "latest_departure": format_time(t + 300),
        "cruise_speed_mps": 15,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=40, help="POSTs measured per level")
    ap.add_argument("--queries", type=int, default=200, help="GET /volumes measured")
    ap.add_argument("--levels", default="0,100,300")
    ap.add_argument("--port", type=int, default=0, help="default: a free port")
    ap.add_argument("--metrics", choices=["on", "off", "both"], default="on", help="both: side by side")
    args = ap.parse_args()

    import json

    from app.bootstrap import build
    from app.domain.airspace import parse_time
    from app.services.operations.submit import submit_operation
    from app.services.records.operations import Endpoint, Intent, OperationState, VolumeKind, VolumeRecord
    from app.settings import DatabaseSettings, Settings

    url = setup_db(os.environ.get("DATABASE_URL", "postgresql://postgres@127.0.0.1:5432/uam"))
    container = build(Settings(database=DatabaseSettings(url=url)))
    from app.services.airspace.importing import import_airspace

    _, airspace = import_airspace(container.ctx, json.loads(DC.read_text()))
    ids = sorted(airspace.vertiports)
    modes = ["on", "off"] if args.metrics == "both" else [args.metrics]
    ports = {m: (args.port if k == 0 and args.port else _free_port()) for k, m in enumerate(modes)}
    servers = {m: _start_server(url, port, m == "on") for m, port in ports.items()}
    rng = random.Random(7)
    rows = []
    load0 = os.getloadavg()
    try:
        clients = {m: _client(servers[m], ports[m]) for m in modes}
        client = clients[modes[0]]
        for c in clients.values():
            c.post("/operations", json=intent_body(rng, ids))  # warm-up: planner construction
        loaded = 0
        load_s = 0.0
        for level in [int(x) for x in args.levels.split(",")]:
            t_load = time.perf_counter()
            while loaded < level:
                b = intent_body(rng, ids)
                op = submit_operation(
                    container.ctx,
                    Intent(
                        origin=Endpoint(vertiport=b["origin"]),
                        destination=Endpoint(vertiport=b["destination"]),
                        earliest_departure=parse_time(b["earliest_departure"]),
                        latest_departure=parse_time(b["latest_departure"]),
                        cruise_speed_mps=15.0,
                    ),
                )
                if op.state is OperationState.PLANNED:
                    accept_with_corridor_contract(container.ctx, op)
                    loaded += 1
            load_s += time.perf_counter() - t_load
            lat: dict[str, list[float]] = {m: [] for m in modes}
            states: dict[str, dict] = {m: {} for m in modes}
            made = []
            for k in range(args.requests * len(modes)):
                m = modes[(0, 1, 1, 0)[k % 4] % len(modes)]  # on, off, off, on: drift cancels out
                t = time.perf_counter()
                r = clients[m].post("/operations", json=intent_body(rng, ids))
                lat[m].append((time.perf_counter() - t) * 1000)
                state = r.json().get("state", r.status_code)
                states[m][state] = states[m].get(state, 0) + 1
                if state == "Planned":
                    made.append(r.json()["id"])
            for op_id in made:  # keep the level exact: the measured intents leave again
                client.delete(f"/operations/{op_id}")
            for m in modes:
                ms = lat[m]
                rows.append((level, m, len(ms), statistics.median(ms), pct(ms, 95), max(ms), states[m]))

        with container.engine.connect() as conn:
            from sqlalchemy import func, select

            from app.adapters.db.tables import operations, volumes

            n_vol = conn.execute(select(func.count()).select_from(volumes)).scalar_one()
            filler_op = conn.execute(select(operations.c.id).limit(1)).scalar_one()
        from shapely.geometry import box

        from app.adapters.db.uow import UnitOfWork

        need = max(0, 10_000 - n_vol)
        filler = []
        for k in range(need):
            lon, lat_ = rng.uniform(-77.12, -76.95), rng.uniform(38.81, 38.95)
            t = T0 + rng.uniform(0, DAY)
            filler.append(
                VolumeRecord(
                    operation_id=filler_op,
                    kind=VolumeKind.CONTRACT,
                    ordinal=10_000 + k,
                    footprint=box(lon, lat_, lon + 0.002, lat_ + 0.002),
                    time_start=t,
                    time_end=t + 60,
                    altitude_lower_m=60,
                    altitude_upper_m=120,
                )
            )
        if filler:  # the contracts alone may already hold more than 10,000 volumes
            with UnitOfWork(container.engine) as uow:
                seq = uow.next_seq()
                uow.conn.execute(volumes.insert(), [{**_vals(v), "seq": seq} for v in filler])
        with container.engine.connect() as conn:
            from sqlalchemy import text

            conn.execute(text("ANALYZE volumes"))
            conn.commit()
            total_vol = conn.execute(select(func.count()).select_from(volumes)).scalar_one()
        qlat, hits = [], []
        from app.domain.airspace import format_time

        for _ in range(args.queries):
            lon, lat_ = rng.uniform(-77.10, -76.97), rng.uniform(38.82, 38.94)
            t = T0 + rng.uniform(0, DAY)
            params = {
                "bbox": f"{lon},{lat_},{lon + 0.012},{lat_ + 0.009}",
                "time_start": format_time(t),
                "time_end": format_time(t + 1800),
            }
            s = time.perf_counter()
            r = client.get("/volumes", params=params)
            qlat.append((time.perf_counter() - s) * 1000)
            hits.append(len(r.json()["features"]))
    finally:
        for server in servers.values():
            server.terminate()
            server.wait(timeout=20)
        container.close()

    print()
    print("POST /operations over HTTP (202: plan under the airspace lock + store + enqueue), DC airspace")
    print(
        f"load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f} (a shared 2-core machine); "
        f"metrics: {' and '.join(modes)}"
    )
    print(
        f"{'accepted contracts':>18} {'metrics':>7} {'n':>4} {'p50 ms':>8} {'p95 ms':>8} "
        f"{'max ms':>8}  states"
    )
    for level, m, n, p50, p95, mx, st in rows:
        print(f"{level:>18} {m:>7} {n:>4} {p50:>8.1f} {p95:>8.1f} {mx:>8.1f}  {st}")
    first = [r for r in rows if r[1] == modes[0]]
    if len(first) > 1 and first[0][4] > 0:
        print(f"p95 growth {first[0][0]} -> {first[-1][0]} contracts: x{first[-1][4] / first[0][4]:.2f}")
    if len(modes) == 2:
        print()
        print("| accepted contracts | POST p95 metrics on | off | on vs off | target |")
        print("|---|---|---|---|---|")
        for on, off in zip(rows[0::2], rows[1::2], strict=True):
            print(
                f"| {on[0]} | {on[4]:.1f} ms | {off[4]:.1f} ms | "
                f"{100 * (on[4] / off[4] - 1):+.1f} % | <= +5 % |"
            )
    print(
        f"(contracts loaded through submit_operation + repositories with corridor OVs, no Monte-Carlo; "
        f"{load_s:.1f} s to load)"
    )
    print()
    print(f"GET /volumes over HTTP: {total_vol} stored volumes, ~1 km x 1 km box, 30-min window")
    print(
        f"  n={len(qlat)} p50={statistics.median(qlat):.1f} ms p95={pct(qlat, 95):.1f} ms "
        f"max={max(qlat):.1f} ms, mean hits {statistics.mean(hits):.1f}"
    )
    print("targets: POST p95 <= 300 ms at 300 contracts; GET /volumes p95 <= 30 ms at 10,000 volumes")
    return 0


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _start_server(url: str, port: int, metrics: bool) -> subprocess.Popen:
    """``python -m app serve`` on ``port``; measures the service path, not token checks (no auth)."""
    env = {
        **os.environ,
        "DATABASE_URL": url,
        "PYTHONPATH": str(REPO),
        "AUTH_MODE": "none",
        "METRICS_ENABLED": "true" if metrics else "false",
    }
    return subprocess.Popen(
        [sys.executable, "-m", "app", "serve", "--port", str(port), "--log-level", "warning"],
        env=env,
        cwd=REPO,
    )


def _client(server: subprocess.Popen, port: int) -> httpx.Client:
    base = f"http://127.0.0.1:{port}"
    for _ in range(150):
        if server.poll() is not None:
            raise SystemExit("the API server exited (port in use?)")
        try:
            httpx.get(f"{base}/healthz", timeout=1)
            break
        except httpx.HTTPError:
            time.sleep(0.2)
    return httpx.Client(base_url=base, timeout=60)


def _vals(v) -> dict:
    from app.adapters.db.volume_repository import _volume_values

    d = _volume_values(v, 0)
    d.pop("seq")
    return d


if __name__ == "__main__":
    sys.exit(main())
