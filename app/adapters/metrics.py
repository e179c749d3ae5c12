"""Prometheus metrics (prometheus-client): the :class:`app.services.process_ports.Metrics` the use cases call,
the outbox's counters, the figures read from the database at scrape time, and a worker's HTTP server.

Every metric is prefixed ``uam_``, in base units (``_seconds``, ``_total`` for counters); labels come
from bounded sets (a use case is a module name, a stage a job stage, a state an operation state), never
an operation id, an owner or a token. One registry per process (prometheus-client's default one, which
also carries the ``process_*`` figures: resident memory, CPU, open files).
"""

from __future__ import annotations

import json
import logging
import os
import platform
import re
import socket
import threading
from importlib import metadata
from pathlib import Path

import psycopg
from prometheus_client import REGISTRY, Counter, Histogram, Info, start_http_server
from prometheus_client.core import GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from sqlalchemy import Engine

log = logging.getLogger(__name__)

_FAST = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
_SLOW = (0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 20.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1200.0)

PLAN_SECONDS = Histogram(
    "uam_plan_duration_seconds", "One route search (scheduler + A*), seconds", ["outcome"], buckets=_FAST
)
PLAN_EXPANSIONS = Histogram(
    "uam_plan_expansions",
    "A* node expansions of one route search",
    ["outcome"],
    buckets=(10, 30, 100, 300, 1000, 3000, 10_000, 30_000, 100_000, 300_000, 1_000_000),
)
LOCK_WAIT = Histogram(
    "uam_airspace_lock_wait_seconds", "Waiting for the airspace lock, seconds", ["use_case"], buckets=_FAST
)
LOCK_HOLD = Histogram(
    "uam_airspace_lock_hold_seconds", "Holding the airspace lock, seconds", ["use_case"], buckets=_FAST
)
JOB_STAGE = Histogram(
    "uam_contract_job_stage_duration_seconds",
    "One stage of a contract job, seconds",
    ["stage"],
    buckets=_SLOW,
)
JOB_SECONDS = Histogram(
    "uam_contract_job_duration_seconds", "One contract job, seconds", ["outcome"], buckets=_SLOW
)
AIRCRAFT = Counter("uam_monte_carlo_aircraft_simulated_total", "Monte-Carlo aircraft simulated")
TRANSITIONS = Counter(
    "uam_conformance_transitions_total", "Flight state changes of the monitor", ["from_state", "to_state"]
)
REPORTS_INGESTED = Counter("uam_telemetry_reports_ingested_total", "Position reports taken")
REPORTS_REFUSED = Counter(
    "uam_telemetry_reports_refused_total", "Position reports refused (whole batches)", ["reason"]
)
VIEW_SYNC = Histogram(
    "uam_airspace_view_sync_duration_seconds",
    "Bringing the in-memory airspace view up to date, seconds (kind: rebuild | changes)",
    ["kind"],
    buckets=_FAST,
)
OUTBOX_DELIVERED = Counter("uam_outbox_delivered_total", "F3548 notifications delivered to peer USSs")
OUTBOX_RETRIED = Counter("uam_outbox_retried_total", "F3548 notification attempts to be retried")
OUTBOX_FAILED = Counter("uam_outbox_failed_total", "F3548 notifications given up (permanent or exhausted)")
OUTBOX_LATENCY = Histogram(
    "uam_outbox_delivery_latency_seconds",
    "From a notification's queueing to its delivery, seconds",
    buckets=(0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0, 900.0, 3600.0),
)
BUILD = Info("uam_build", "Version of the service and its runtime")

_SNAKE = re.compile(r"(?<!^)(?=[A-Z])")


class PrometheusMetrics:
    """The :class:`app.services.process_ports.Metrics` port on the process's Prometheus registry."""

    def lock_waited(self, use_case: str, seconds: float) -> None:
        LOCK_WAIT.labels(use_case).observe(seconds)

    def lock_held(self, use_case: str, seconds: float) -> None:
        LOCK_HOLD.labels(use_case).observe(seconds)

    def planned(self, seconds: float, expansions: int, found: bool) -> None:
        outcome = "route" if found else "no_route"
        PLAN_SECONDS.labels(outcome).observe(seconds)
        PLAN_EXPANSIONS.labels(outcome).observe(expansions)

    def job_stage(self, stage: str, seconds: float) -> None:
        JOB_STAGE.labels(stage).observe(seconds)

    def aircraft_simulated(self, count: int) -> None:
        AIRCRAFT.inc(count)

    def conformance_transition(self, from_state: str, to_state: str) -> None:
        TRANSITIONS.labels(from_state, to_state).inc()

    def telemetry_ingested(self, reports: int) -> None:
        REPORTS_INGESTED.inc(reports)

    def telemetry_refused(self, reports: int, reason: str) -> None:
        REPORTS_REFUSED.labels(_SNAKE.sub("_", reason).lower()).inc(reports)

    def view_synced(self, kind: str, seconds: float) -> None:
        VIEW_SYNC.labels(kind).observe(seconds)


def job_done(seconds: float, outcome: str | None) -> None:
    """One contract job ran ``seconds``; ``outcome``: its final state, None (nothing to do) or "error"."""
    JOB_SECONDS.labels(outcome or "none").observe(seconds)


def outbox_round(delivered: int, retried: int, failed: int, latencies_s: list[float]) -> None:
    """One outbox round's outcomes, and each delivered notification's queued-to-delivered seconds."""
    OUTBOX_DELIVERED.inc(delivered)
    OUTBOX_RETRIED.inc(retried)
    OUTBOX_FAILED.inc(failed)
    for s in latencies_s:
        OUTBOX_LATENCY.observe(s)


# -------------------------------------------------------------------- read at scrape time

# One round trip: operations by state (GROUP BY over operations_state_idx), the contract queue's depth
# and its oldest job's age (procrastinate's tables: the lowest queued id, and when it was deferred),
# outbox items pending (a partial index), workers heart-beating.
_SCRAPE_SQL = """
SELECT 'operations' AS k, state AS label, count(*)::float8 AS v FROM operations GROUP BY state
UNION ALL
SELECT 'queued', NULL, count(*)::float8 FROM procrastinate_jobs
  WHERE status = 'todo' AND queue_name = %(queue)s
UNION ALL
SELECT 'oldest', NULL, COALESCE((
  SELECT EXTRACT(EPOCH FROM now() - min(e.at)) FROM procrastinate_events e
  WHERE e.type = 'deferred' AND e.job_id = (
    SELECT min(id) FROM procrastinate_jobs WHERE status = 'todo' AND queue_name = %(queue)s)
), 0)::float8
UNION ALL
SELECT 'outbox', NULL, count(*)::float8 FROM uss_outbox WHERE delivered_at IS NULL AND failed_at IS NULL
UNION ALL
SELECT 'workers', NULL, count(*)::float8 FROM procrastinate_workers
  WHERE last_heartbeat > now() - make_interval(secs => %(alive_s)s)
"""

OPERATION_STATES = (
    "Planned", "Accepted", "Activated", "Nonconforming", "Contingent", "Ended", "Rejected", "Cancelled"
)  # fmt: skip


class DatabaseCollector(Collector):
    """The figures kept in the database, read with one query at each scrape (the API serves them; every
    API replica reports the same values, so aggregate them with ``max``).

    It keeps one connection of its own (autocommit, opened at the first scrape, opened again after a
    failure): a scrape is one round trip, and never waits for the request pool."""

    def __init__(self, url: str, queue: str, alive_s: float, connect_timeout_s: float = 2.0) -> None:
        self.url, self.queue, self.alive_s, self.timeout = url, queue, alive_s, connect_timeout_s
        self._conn: psycopg.Connection | None = None
        self._mutex = threading.Lock()

    def describe(self) -> list[Metric]:
        return []  # read lazily: registering must not query the database

    def close(self) -> None:
        with self._mutex:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    def _rows(self) -> list[tuple[str, str | None, float]]:
        with self._mutex:
            for again in (False, True):
                try:
                    if self._conn is None or self._conn.closed:
                        self._conn = psycopg.connect(
                            self.url, autocommit=True, connect_timeout=max(1, int(self.timeout))
                        )
                    params = {"queue": self.queue, "alive_s": self.alive_s}
                    return self._conn.execute(_SCRAPE_SQL, params).fetchall()
                except psycopg.Error:
                    if self._conn is not None:
                        self._conn.close()
                    self._conn = None
                    if again:
                        raise
        raise AssertionError("unreachable")

    def collect(self) -> list[Metric]:
        ops = GaugeMetricFamily("uam_operations", "Operations stored, by state", labels=["state"])
        queued = GaugeMetricFamily("uam_contract_queue_depth", "Contract jobs queued (not yet started)")
        oldest = GaugeMetricFamily(
            "uam_contract_queue_oldest_age_seconds", "Age of the oldest queued contract job (0: none)"
        )
        outbox = GaugeMetricFamily("uam_outbox_pending", "F3548 notifications not yet delivered or failed")
        workers = GaugeMetricFamily("uam_workers_alive", "Contract workers heart-beating")
        up = GaugeMetricFamily("uam_database_scrape_ok", "1 when the database figures could be read")
        try:
            rows = self._rows()
        except psycopg.Error as exc:  # a scrape never fails for the database: the figures are left out
            log.warning("metrics: database figures unavailable (%s)", type(exc).__name__)
            up.add_metric([], 0)
            return [up]
        counts = dict.fromkeys(OPERATION_STATES, 0.0)
        singles = {"queued": queued, "oldest": oldest, "outbox": outbox, "workers": workers}
        for kind, label, value in rows:
            if kind == "operations":
                counts[str(label)] = value
            else:
                singles[kind].add_metric([], value)
        for state, n in counts.items():
            ops.add_metric([state], n)
        up.add_metric([], 1)
        return [ops, queued, oldest, outbox, workers, up]


class PoolCollector(Collector):
    """The SQLAlchemy connection pool of this process."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine

    def describe(self) -> list[GaugeMetricFamily]:
        return []

    def collect(self) -> list[GaugeMetricFamily]:
        pool = self.engine.pool
        in_use = GaugeMetricFamily("uam_db_pool_connections_in_use", "Pooled connections checked out")
        size = GaugeMetricFamily("uam_db_pool_size", "Connections the pool keeps")
        in_use.add_metric([], float(getattr(pool, "checkedout", lambda: 0)()))
        size.add_metric([], float(getattr(pool, "size", lambda: 0)()))
        return [in_use, size]


class MemoryLimitCollector(Collector):
    """The cgroup memory limit of this process (v2 ``memory.max`` or v1), beside prometheus-client's
    ``process_resident_memory_bytes``: how close the process is to being killed. Absent when unlimited."""

    FILES = (Path("/sys/fs/cgroup/memory.max"), Path("/sys/fs/cgroup/memory/memory.limit_in_bytes"))

    def describe(self) -> list[Metric]:
        return []

    def collect(self) -> list[Metric]:
        for path in self.FILES:
            try:
                raw = path.read_text().strip()
            except OSError:
                continue
            if raw.isdigit() and int(raw) < 1 << 60:  # "max" / a huge v1 value: no limit
                limit = GaugeMetricFamily("uam_process_memory_limit_bytes", "cgroup memory limit")
                limit.add_metric([], float(raw))
                return [limit]
            return []
        return []


class _Switch(Collector):
    """A collector whose target the latest container sets (tests build many in one process)."""

    def __init__(self) -> None:
        self.target: Collector | None = None

    def describe(self) -> list[Metric]:
        return []

    def collect(self) -> list[Metric]:
        return list(self.target.collect()) if self.target is not None else []


_POOL = _Switch()
_DATABASE = _Switch()
REGISTRY.register(_POOL)
REGISTRY.register(_DATABASE)
REGISTRY.register(MemoryLimitCollector())


def _version() -> str:
    try:
        return metadata.version("uam-deconfliction")
    except metadata.PackageNotFoundError:
        return "0+unknown"


BUILD.info({"version": _version(), "python": platform.python_version(), "role": "unknown"})


def install(
    engine: Engine, role: str, database_url: str, queue: str = "contracts", alive_s: float = 60.0
) -> PrometheusMetrics:
    """This process's metrics: the pool of ``engine``; for ``role`` "api" also the database figures
    (read on a connection of their own to ``database_url``)."""
    BUILD.info({"version": _version(), "python": platform.python_version(), "role": role})
    _POOL.target = PoolCollector(engine)
    if role == "api":
        close()
        _DATABASE.target = DatabaseCollector(database_url, queue, alive_s)
    return PrometheusMetrics()


def close() -> None:
    """Close the database figures' connection (the container closes)."""
    if isinstance(_DATABASE.target, DatabaseCollector):
        _DATABASE.target.close()


def serve(host: str, port: int, sd_dir: Path | None = None) -> tuple[int, Path | None]:
    """Serve ``/metrics`` on ``host:port`` (0: a free port) in a daemon thread. With ``sd_dir``, write a
    Prometheus file_sd target file there (``<host>-<pid>.json``). Returns (port, that file).

    A port already taken (another worker on the host) is no reason to stop deciding contracts: the
    worker serves on a free port instead and says so (a warning; its configured target is down)."""
    try:
        server, _thread = start_http_server(port, addr=host)
    except OSError as exc:
        if port == 0:
            raise
        log.warning("metrics port %d unavailable (%s): serving on a free port instead", port, exc.strerror)
        server, _thread = start_http_server(0, addr=host)
    bound = int(server.server_port)
    target_file = None
    if sd_dir is not None:
        sd_dir.mkdir(parents=True, exist_ok=True)
        target_file = sd_dir / f"{socket.gethostname()}-{os.getpid()}.json"
        address = socket.gethostname() if host in ("0.0.0.0", "::") else host
        tmp = target_file.with_suffix(".tmp")
        tmp.write_text(json.dumps([{"targets": [f"{address}:{bound}"], "labels": {"role": "worker"}}]))
        tmp.replace(target_file)  # atomic: Prometheus never reads half a file
    log.info("metrics on http://%s:%d/metrics", host, bound)
    return bound, target_file
