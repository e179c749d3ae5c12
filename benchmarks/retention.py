"""A simulated week at metro rates: does the live set stay at steady state, does a restart stay fast?

Its own database (``--database``, default ``uam_bench_retention``; dropped and made again), migrated,
with the DC airspace. Flights depart at ``--flights-per-hour`` (10,000) over ``--days`` (7) before now
and up to ``--plan-ahead-s`` (1 h) after it; each flies ``--flight-s`` (900 s) and is Accepted with
``--volumes-per-flight`` contract volumes (scaled down from a real contract's tens: the live set's
volume count is what a rebuild reads, and it is printed), ``--reports-per-flight`` position reports,
two operator events (accepted, ended) and one delivered outbox notification.

Steps (all times relative to now; the data is written in bulk with COPY into the tables the
repositories write, one simulated hour at a time):

1. Empty history: only the flights still live now are stored (their volumes through
   ``VolumeRepository.add_many``). Measured: a process's start-up rebuild (a fresh
   :class:`app.services.airspace_view.AirspaceView` synced, median of 3) and ``GET /volumes`` (in
   process, FastAPI TestClient: 1 km boxes over DC for the next 10 minutes, p95 of ``--queries``).
2. The week: the database is made again and every simulated hour, the janitor makes its partitions
   (:func:`app.bootstrap.maintain_partitions` with that hour as now), the hour's flights are stored
   (Accepted, with their history rows), and the janitor's one indexed query
   (``OperationRepository.past_end``) finds what expired by the end of the hour, which is ended in one
   UPDATE (the bulk stand-in for :func:`app.services.operations.expiry.expire`, whose per-operation
   notifications and events are written as history rows). The live set is counted each simulated day.
   The volumes of ended flights are not stored: the service deletes them when an operation ends.
3. With the week stored: the rebuild and ``GET /volumes`` again; the hot partitions' sizes; the time
   to drop the oldest day's partitions (the janitor's retention, :func:`maintain_partitions`).

Targets (issue 23): the live set at the metro's steady state, not the week's total; the rebuild
<= 5 s with a week of history and within 1.2x of the empty history; GET /volumes p95 <= 30 ms. Prints
a table, with the load average (the machine may be shared).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import sys
import time
import uuid
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import psycopg
from psycopg import sql

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"

from app.settings import AuthSettings, DatabaseSettings, RetentionSettings, Settings  # noqa: E402

HOUR, DAY = 3600.0, 86400.0
LON, LAT = (-77.12, -76.95), (38.81, 38.95)  # WGS84, inside the DC airspace
STEP_DEG = 0.0015  # a volume's footprint: about 130 m x 170 m


def connect(url: str) -> psycopg.Connection:
    """An autocommit connection, waiting up to 5 minutes for a free slot (the server is shared)."""
    deadline = time.monotonic() + 300
    while True:
        try:
            return psycopg.connect(url, autocommit=True)
        except psycopg.OperationalError as exc:
            if "too many clients" not in str(exc) or time.monotonic() > deadline:
                raise
            time.sleep(2.0)


def dt(t: float) -> datetime:
    return datetime.fromtimestamp(t, UTC)


def fresh_database(admin_url: str, name: str) -> str:
    """Drop and make ``name``, migrate it to head, import the DC airspace; returns its URL."""
    from app.adapters.db.migrate import upgrade_to_head
    from app.bootstrap import build
    from app.services.airspace.importing import import_airspace

    base = admin_url.rpartition("/")[0]
    with connect(f"{base}/postgres") as conn:
        conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name)))
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
    url = f"{base}/{name}"
    upgrade_to_head(DatabaseSettings(url=url).sqlalchemy_url)
    c = build(Settings(database=DatabaseSettings(url=url)))
    try:
        import_airspace(c.ctx, json.loads(DC.read_text()))
    finally:
        c.close()
    return url


class Fleet:
    """The flights of the simulation: departure times at a steady rate, random boxes over DC."""

    def __init__(self, args: argparse.Namespace, now: float) -> None:
        self.a = args
        self.now = now
        self.rng = random.Random(1)

    def departures(self, t0: float, t1: float) -> list[float]:
        n = round((t1 - t0) / HOUR * self.a.flights_per_hour)
        return [t0 + (t1 - t0) * (k + 0.5) / n for k in range(n)]

    def ends(self, dep: float) -> float:
        return dep + self.a.flight_s

    def volumes(self, op_id: uuid.UUID, dep: float) -> list[Any]:
        from shapely.geometry import box

        from app.services.records.operations import VolumeKind, VolumeRecord

        n = self.a.volumes_per_flight
        lon, lat = self.rng.uniform(*LON), self.rng.uniform(*LAT)
        span = self.a.flight_s / n
        return [
            VolumeRecord(
                operation_id=op_id,
                kind=VolumeKind.CONTRACT,
                ordinal=k,
                footprint=box(lon + k * STEP_DEG, lat, lon + (k + 1) * STEP_DEG, lat + STEP_DEG),
                time_start=dep + k * span,
                time_end=dep + (k + 1) * span,
                altitude_lower_m=60.0,
                altitude_upper_m=120.0,
            )
            for k in range(n)
        ]


OP_COLUMNS = (
    "id, owner, state, ovn, intent, origin, destination, earliest_departure, latest_departure, "
    "cruise_speed_mps, aircraft_type, altitude_lower_m, altitude_upper_m, monte_carlo, departure, arrival, "
    "deadline_at, seq, decided_at, ends_at, created_at, updated_at, activated_at, last_report_at"
)


def write_flights(conn: psycopg.Connection, fleet: Fleet, deps: list[float], sim_now: float) -> list[Any]:
    """Store flights departing at ``deps`` (Accepted) with their history rows up to ``sim_now``;
    returns (id, departure) of each."""
    a = fleet.a
    rows = [(uuid.uuid4(), d) for d in deps]
    with conn.cursor() as cur:
        with cur.copy(f"COPY operations ({OP_COLUMNS}) FROM STDIN") as cp:
            for op_id, d in rows:
                p = f"SRID=4326;POINT({fleet.rng.uniform(*LON)} {fleet.rng.uniform(*LAT)})"
                planned = dt(d - 1800)
                cp.write_row(
                    (op_id, f"operator{hash(op_id) % 50}", "Accepted", "ovn", "{}", p, p, dt(d), dt(d + 60),
                     15.0, "generic", 60.0, 120.0, "{}", dt(d), dt(fleet.ends(d)), dt(d), 1, planned,
                     dt(fleet.ends(d)), planned, planned, None, None)
                )  # fmt: skip
        flown = [(op_id, d) for op_id, d in rows if d < sim_now]
        with cur.copy(
            "COPY telemetry (operation_id, time, position, altitude_m, ground_speed_mps, conforming) "
            "FROM STDIN"
        ) as cp:
            for op_id, d in flown:
                for k in range(a.reports_per_flight):
                    t = d + (k + 0.5) * a.flight_s / a.reports_per_flight
                    if t < sim_now:
                        p = f"SRID=4326;POINT({fleet.rng.uniform(*LON)} {fleet.rng.uniform(*LAT)})"
                        cp.write_row((op_id, dt(t), p, 90.0, 15.0, True))
        with cur.copy("COPY operator_events (owner, operation_id, kind, payload, time) FROM STDIN") as cp:
            for op_id, d in rows:
                cp.write_row(("operator", op_id, "state", '{"to": "Accepted"}', dt(d - 1800)))
        with cur.copy(
            "COPY uss_outbox (peer_base_url, operational_intent_id, payload, created_at, delivered_at, "
            "attempts, last_status) FROM STDIN"
        ) as cp:
            for op_id, d in rows:
                cp.write_row(("http://peer.example", op_id, "{}", dt(d - 1800), dt(d - 1799), 1, 204))
    return rows


def expire_due(engine: Any, sim_now: float, expire_after_s: float) -> tuple[int, float]:
    """The janitor's query at ``sim_now`` (OperationRepository.past_end), then the operations it finds
    Ended in one UPDATE, with their 'ended' events; returns (ended, the query's seconds)."""
    from sqlalchemy import text

    from app.adapters.db.repositories import OperationRepository

    total, spent = 0, 0.0
    while True:
        with engine.begin() as conn:
            t = time.perf_counter()
            due = OperationRepository(conn).past_end(sim_now, sim_now - expire_after_s, sim_now - 120, 50_000)
            spent += time.perf_counter() - t
            if not due:
                return total, spent
            ids = [i for i, _ in due]
            conn.execute(
                text(
                    "UPDATE operations SET state = 'Ended', rejection_reason = 'expired', "
                    "version = version + 1, updated_at = to_timestamp(:t) WHERE id = ANY(:ids)"
                ),
                {"ids": ids, "t": sim_now},
            )
            conn.execute(
                text(
                    "INSERT INTO operator_events (owner, operation_id, kind, payload, time) "
                    "SELECT owner, id, 'state', CAST(:p AS jsonb), to_timestamp(:t) FROM operations "
                    "WHERE id = ANY(:ids)"
                ),
                {"ids": ids, "t": sim_now, "p": json.dumps({"to": "Ended", "reason": "expired"})},
            )
            total += len(ids)


def store_live_volumes(container: Any, fleet: Fleet, rows: list[Any]) -> int:
    """The volumes of the flights still live now, through the repository (bulk insert)."""
    from sqlalchemy import text

    live = [(i, d) for i, d in rows if fleet.ends(d) + fleet.a.expire_after_s >= fleet.now]
    with container.ctx.uow() as uow:
        vols = [v for i, d in live for v in fleet.volumes(i, d)]
        uow.volumes.add_many(vols, 1)
    with container.engine.begin() as conn:  # their ends_at was written with the operation
        conn.execute(text("ANALYZE volumes"))
    return len(vols)


def measure_rebuild(container: Any, now: float, runs: int = 3) -> tuple[float, int]:
    """Median seconds of a fresh view's sync (a process's start-up rebuild at the simulated ``now``),
    and the owners indexed."""
    from app.services.airspace_view import AirspaceView

    times, owners = [], 0
    for _ in range(runs):
        view = AirspaceView(container.settings.planning, clock=lambda: now)
        t = time.perf_counter()
        with container.ctx.uow() as uow:
            view.sync(uow, uow.state.peek())
        times.append(time.perf_counter() - t)
        owners = len(view.index.owners())
    return statistics.median(times), owners


def measure_volumes(container: Any, now: float, queries: int) -> tuple[float, float]:
    """p50 and p95 (s) of GET /volumes: a 1 km box over DC, the next 10 minutes."""
    from fastapi.testclient import TestClient

    from app.api.app import create_app

    rng = random.Random(2)
    times = []
    with TestClient(create_app(container=container)) as client:
        for k in range(queries + 5):
            lon, lat = rng.uniform(*LON), rng.uniform(*LAT)
            params = {
                "bbox": f"{lon},{lat},{lon + 0.012},{lat + 0.009}",
                "time_start": dt(now).strftime("%Y-%m-%dT%H:%M:%SZ"),
                "time_end": dt(now + 600).strftime("%Y-%m-%dT%H:%M:%SZ"),
            }
            t = time.perf_counter()
            r = client.get("/volumes", params=params)
            spent = time.perf_counter() - t
            assert r.status_code == 200, r.text
            if k >= 5:  # warm-up
                times.append(spent)
    times.sort()
    return statistics.median(times), times[int(0.95 * (len(times) - 1))]


def sizes(conn: psycopg.Connection, now: float) -> list[tuple[str, int, int]]:
    """(partition, rows, bytes) of today's partition of each table."""
    out = []
    day = dt(now).strftime("%Y%m%d")
    for table in ("volumes", "telemetry", "operator_events", "uss_outbox"):
        name = f"{table}_p{day}"
        n = conn.execute(sql.SQL("SELECT count(*) FROM {}").format(sql.Identifier(name))).fetchone()
        b = conn.execute("SELECT pg_total_relation_size(%s)", (name,)).fetchone()
        out.append((name, int(n[0]), int(b[0])))
    return out


def table_bytes(conn: psycopg.Connection) -> dict[str, int]:
    return {
        t: int(
            conn.execute(
                "SELECT coalesce(sum(pg_total_relation_size(inhrelid)), 0) FROM pg_inherits "
                "WHERE inhparent = %s::regclass",
                (t,),
            ).fetchone()[0]
        )
        for t in ("volumes", "telemetry", "operator_events", "uss_outbox")
    }


def live_count(conn: psycopg.Connection) -> int:
    states = ["Planned", "Accepted", "Activated", "Nonconforming", "Contingent"]
    return int(conn.execute("SELECT count(*) FROM operations WHERE state = ANY(%s)", (states,)).fetchone()[0])


def run(args: argparse.Namespace) -> None:
    from app.bootstrap import build, maintain_partitions
    from app.settings import OperationsSettings

    admin = os.environ.get("DATABASE_URL", "postgresql://postgres@127.0.0.1:5432/postgres")
    now = time.time()
    fleet = Fleet(args, now)
    start = now - args.days * DAY
    end = now + args.plan_ahead_s
    first_live = now - args.flight_s - args.expire_after_s
    keep_all = RetentionSettings(days=args.days + 30)

    def settings(url: str, retention: RetentionSettings = keep_all) -> Settings:
        return Settings(
            database=DatabaseSettings(url=url, pool_size=2),  # the server's connections are shared
            operations=OperationsSettings(expire_after_s=args.expire_after_s),
            retention=retention,
            auth=AuthSettings(mode="none"),  # loopback, in process
        )

    if args.reuse_week:  # the week stored by an earlier run: its simulated now, from its departures
        with connect(f"{admin.rpartition('/')[0]}/{args.database}") as conn:
            last = float(
                conn.execute("SELECT extract(epoch FROM max(departure)) FROM operations").fetchone()[0]
            )
        now = last + HOUR / args.flights_per_hour / 2 - args.plan_ahead_s
        fleet = Fleet(args, now)
        start, end = now - args.days * DAY, now + args.plan_ahead_s
        first_live = now - args.flight_s - args.expire_after_s

    # 1. empty history: the live flights only
    url = fresh_database(admin, args.database + "_empty")
    c = build(settings(url))
    with connect(url) as conn:
        rows = write_flights(conn, fleet, fleet.departures(first_live, end), now)
    store_live_volumes(c, fleet, rows)
    expire_due(c.engine, now, args.expire_after_s)
    with connect(url) as conn:
        conn.execute("VACUUM ANALYZE")
        empty_live = live_count(conn)
    empty_rebuild, empty_owners = measure_rebuild(c, now)
    empty_p50, empty_p95 = measure_volumes(c, now, args.queries)
    c.close()
    print(f"empty history: {empty_live} live, rebuild {empty_rebuild:.2f} s", flush=True)

    # 2. the week, one simulated hour at a time
    url = (
        f"{admin.rpartition('/')[0]}/{args.database}"
        if args.reuse_week
        else fresh_database(admin, args.database)
    )
    c = build(settings(url))
    fleet = Fleet(args, now)
    t_write = time.perf_counter()
    daily_live: list[int] = []
    query_s: list[float] = []
    stored = 0
    h = start
    with connect(url) as conn:
        while h < end and not args.reuse_week:
            h1 = min(h + HOUR, end)
            sim_now = min(h1, now)
            if h == start or int((h - start) // DAY) != int((h - HOUR - start) // DAY):
                maintain_partitions(c.engine, c.settings, now=sim_now)
            rows = write_flights(conn, fleet, fleet.departures(h, h1), sim_now)
            stored += len(rows)
            if h1 >= first_live:
                store_live_volumes(c, fleet, rows)
            _, spent = expire_due(c.engine, sim_now, args.expire_after_s)
            query_s.append(spent)
            if int((h1 - start) // DAY) != int((h - start) // DAY) or h1 >= end:
                daily_live.append(live_count(conn))  # (flights are stored up to this simulated hour)
                print(f"  day {len(daily_live)}: {stored} stored, {daily_live[-1]} live", flush=True)
            h = h1
        if not args.reuse_week:
            conn.execute("VACUUM ANALYZE")
    write_s = time.perf_counter() - t_write
    for _ in range(8 - len(query_s)):  # (more than psycopg's prepare threshold: generic plans too)
        query_s.append(expire_due(c.engine, now, args.expire_after_s)[1])
    with connect(url) as conn:
        week_live = live_count(conn)
        total_ops = int(conn.execute("SELECT count(*) FROM operations").fetchone()[0])
        hot = sizes(conn, now)
        before = table_bytes(conn)
    week_rebuild, week_owners = measure_rebuild(c, now)
    week_p50, week_p95 = measure_volumes(c, now, args.queries)

    # 3. retention: drop the oldest day
    with connect(url) as conn:
        oldest = min(
            float(conn.execute("SELECT extract(epoch FROM min(time)) FROM telemetry").fetchone()[0]),
            float(conn.execute("SELECT extract(epoch FROM min(created_at)) FROM uss_outbox").fetchone()[0]),
        )
    oldest_day_end = (oldest // DAY + 1) * DAY
    drop_settings = settings(url, RetentionSettings(days=max((now - oldest_day_end) / DAY - 1e-6, 1e-6)))
    t = time.perf_counter()
    dropped = maintain_partitions(c.engine, drop_settings, now=now)
    drop_s = time.perf_counter() - t
    with connect(url) as conn:
        after = table_bytes(conn)
        still_live = live_count(conn)
    c.close()
    load = os.getloadavg()

    def mib(b: int) -> str:
        return f"{b / 2**20:,.0f} MiB"

    print()
    print(
        f"Simulated {args.days:g} days at {args.flights_per_hour:,} flights/h (flight {args.flight_s:g} s, "
        f"planned {args.plan_ahead_s:g} s ahead, OPERATIONS_EXPIRE_AFTER_S {args.expire_after_s:g}); "
        f"per flight {args.volumes_per_flight} volumes (live flights only: the service deletes an ended "
        "flight's), "
        f"{args.reports_per_flight} reports, 2 events, 1 outbox row. "
        + (
            "The week: stored by an earlier run (--reuse-week)."
            if args.reuse_week
            else f"Written in {write_s:.0f} s."
        )
    )
    print(f"Load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (2 cores, shared with other work).")
    print()
    rows_out = [
        ("operations stored (the week's total)", f"{total_ops:,}", ""),
        ("live operations, end of each simulated day",
         ", ".join(f"{n:,}" for n in daily_live) or "(the earlier run's)", "steady"),
        ("live operations now: empty history / week", f"{empty_live:,} / {week_live:,}", "equal"),
        ("janitor's expiry query per round, median / max", f"{statistics.median(query_s) * 1e3:.1f} / "
         f"{max(query_s) * 1e3:.1f} ms", "indexed"),
        ("start-up rebuild, empty history", f"{empty_rebuild:.2f} s ({empty_owners:,} operations)", ""),
        ("start-up rebuild, a week of history", f"{week_rebuild:.2f} s ({week_owners:,} operations)",
         "<= 5 s"),
        ("rebuild ratio week / empty", f"{week_rebuild / empty_rebuild:.2f}x", "<= 1.2x"),
        ("GET /volumes p50 / p95, empty history", f"{empty_p50 * 1e3:.1f} / {empty_p95 * 1e3:.1f} ms", ""),
        ("GET /volumes p50 / p95, a week of history", f"{week_p50 * 1e3:.1f} / {week_p95 * 1e3:.1f} ms",
         "p95 <= 30 ms"),
    ]  # fmt: skip
    rows_out += [(f"hot partition {n}", f"{r:,} rows, {mib(b)}", "") for n, r, b in hot]
    rows_out += [
        (f"{t} (all partitions) before / after the drop", f"{mib(before[t])} / {mib(after[t])}", "")
        for t in before
    ]
    rows_out += [
        ("drop the oldest day (janitor's retention)",
         f"{drop_s * 1e3:.0f} ms, {len(dropped.dropped)} partitions", ""),
        ("partitions kept past retention (live rows)", f"{len(dropped.kept)}", "0"),
        ("live operations after the drop", f"{still_live:,}", f"= {week_live:,}"),
    ]  # fmt: skip
    w0 = max(len(r[0]) for r in rows_out)
    w1 = max(len(r[1]) for r in rows_out)
    print(f"| {'figure':<{w0}} | {'value':<{w1}} | target |")
    print(f"|{'-' * (w0 + 2)}|{'-' * (w1 + 2)}|--------|")
    for name, value, target in rows_out:
        print(f"| {name:<{w0}} | {value:<{w1}} | {target} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--database", default="uam_bench_retention")
    p.add_argument("--flights-per-hour", type=int, default=10_000)
    p.add_argument("--days", type=float, default=7.0)
    p.add_argument("--flight-s", type=float, default=900.0)
    p.add_argument("--plan-ahead-s", type=float, default=3600.0)
    p.add_argument("--expire-after-s", type=float, default=300.0)
    p.add_argument("--volumes-per-flight", type=int, default=4)
    p.add_argument("--reports-per-flight", type=int, default=3)
    p.add_argument("--queries", type=int, default=200)
    p.add_argument(
        "--reuse-week",
        action="store_true",
        help="measure the week an earlier run stored in --database (step 2 skipped; its now is derived)",
    )
    run(p.parse_args())


if __name__ == "__main__":
    main()
