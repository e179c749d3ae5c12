"""Shared fixtures: a throwaway PostGIS database per test session (migrated to head), service
containers on it, the DC scenario, and helpers that run real API / worker processes.

The database server comes from ``DATABASE_URL`` (default postgresql://postgres@127.0.0.1:5432/uam); the
session creates ``uam_test_<pid>`` next to it and drops it at the end. Test databases are copied
(``CREATE DATABASE ... TEMPLATE``) from ``uam_test_template_<key>``, migrated to head once and kept on
the server: ``<key>`` is a digest of the migration scripts and procrastinate's version, so a changed
migration makes a new template (old ones may be dropped at any time, after ``ALTER DATABASE ... WITH
IS_TEMPLATE false``; they are rebuilt when needed).

Tests that use the database (these fixtures, directly or through others) are marked ``db`` at
collection, so ``pytest -m "not db and not bluesky"`` (``make check``) runs exactly the tests that need
neither PostGIS nor a BlueSky start.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import psycopg
import pytest
from psycopg import sql

# Tests of other concerns run without authentication (an explicit setting, never the default);
# the auth tests (tests/unit/test_auth.py, tests/integration/test_uss*.py) choose their own mode.
os.environ.setdefault("AUTH_MODE", "none")

REPO = Path(__file__).resolve().parents[1]
DC_SCENARIO = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
SERVICE_TABLES = (
    "volumes, operations, constraints, procrastinate_events, procrastinate_periodic_defers, "
    "procrastinate_jobs, procrastinate_workers, foreign_intents, uss_subscriptions, uss_outbox, "
    "telemetry, operator_events, flight_plans, flight_planning_requests, user_notifications, uss_reports, "
    "airspace_changes, pad_slots"
)


def _admin_url() -> str:
    return os.environ.get("DATABASE_URL", "postgresql://postgres@127.0.0.1:5432/uam")


def _with_db(url: str, name: str) -> str:
    base, _, _ = url.rpartition("/")
    return f"{base}/{name}"


DB_FIXTURES = frozenset({"database_url", "fresh_db", "container", "processes"})


MAX_XDIST_WORKERS = 4  # each runs its own API, worker and BlueSky processes and database pools


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """``-n auto``: one test process per core, at most :data:`MAX_XDIST_WORKERS` (the server's
    connections are shared)."""
    return max(1, min(os.cpu_count() or 1, MAX_XDIST_WORKERS))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark ``db`` every test that reaches the database through the fixtures above (even indirectly);
    then order the files so that those starting BlueSky come first, then those on the database: with
    ``--dist loadfile`` the long files start first and the short ones fill the gaps at the end."""
    for item in items:
        if DB_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.db)
    weight: dict[str, int] = {}
    for item in items:
        w = 0 if item.get_closest_marker("bluesky") else 1 if item.get_closest_marker("db") else 2
        weight[item.nodeid.split("::")[0]] = min(w, weight.get(item.nodeid.split("::")[0], 2))
    items.sort(key=lambda item: weight[item.nodeid.split("::")[0]])  # stable: in-file order kept


def _schema_key() -> str:
    """What the migrated schema depends on: the migration scripts and procrastinate's version (its SQL)."""
    h = hashlib.sha256(importlib.metadata.version("procrastinate").encode())
    root = REPO / "migrations"
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in (".py", ".mako", ".ini")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:12]


def migrated_template() -> str:
    """The name of a database migrated to head, built on first use and kept on the server (see above).

    Built under a temporary name and renamed when the migrations succeeded, under an advisory lock, so
    concurrent test sessions (pytest-xdist workers, other checkouts) build it once and never copy a
    half-migrated one.
    """
    from app.adapters.db.migrate import upgrade_to_head
    from app.settings import DatabaseSettings

    name = f"uam_test_template_{_schema_key()}"
    with psycopg.connect(_with_db(_admin_url(), "postgres"), autocommit=True) as conn:
        conn.execute("SELECT pg_advisory_lock(hashtext(%s))", (name,))
        try:
            if conn.execute("SELECT 1 FROM pg_database WHERE datname = %s", (name,)).fetchone() is None:
                building = f"{name}_building_{os.getpid()}"
                _drop(conn, building)
                conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(building)))
                try:
                    upgrade_to_head(DatabaseSettings(url=_with_db(_admin_url(), building)).sqlalchemy_url)
                    # no connections (so autovacuum leaves it alone and copies never find it in use)
                    conn.execute(
                        sql.SQL("ALTER DATABASE {} WITH IS_TEMPLATE true ALLOW_CONNECTIONS false").format(
                            sql.Identifier(building)
                        )
                    )
                    _in_use_retried(
                        conn,
                        sql.SQL("ALTER DATABASE {} RENAME TO {}").format(
                            sql.Identifier(building), sql.Identifier(name)
                        ),
                    )
                finally:
                    _drop(conn, building)
        finally:
            conn.execute("SELECT pg_advisory_unlock(hashtext(%s))", (name,))
    return name


def create_database(name: str) -> str:
    """A new database ``name`` next to ``DATABASE_URL``, migrated to head (a copy of the template); its URL.

    An existing database of that name is dropped first. Drop it with :func:`drop_database`.
    """
    template = migrated_template()
    with psycopg.connect(_with_db(_admin_url(), "postgres"), autocommit=True) as conn:
        _drop(conn, name)
        _in_use_retried(
            conn,
            sql.SQL("CREATE DATABASE {} TEMPLATE {}").format(sql.Identifier(name), sql.Identifier(template)),
        )
    return _with_db(_admin_url(), name)


def _in_use_retried(conn: psycopg.Connection, statement: sql.Composed, tries: int = 10) -> None:
    """Run ``statement``, again while the server says its source database is in use (a connection
    still closing or an autovacuum worker slow to stop, on a loaded machine)."""
    for k in range(tries):
        try:
            conn.execute(statement)
            return
        except psycopg.errors.ObjectInUse:
            if k == tries - 1:
                raise
            time.sleep(1.0)


def drop_database(name: str) -> None:
    with psycopg.connect(_with_db(_admin_url(), "postgres"), autocommit=True) as conn:
        _drop(conn, name)


def _drop(conn: psycopg.Connection, name: str) -> None:
    """Drop database ``name`` if it exists (a template too)."""
    row = conn.execute("SELECT datistemplate FROM pg_database WHERE datname = %s", (name,)).fetchone()
    if row is not None and row[0]:
        conn.execute(sql.SQL("ALTER DATABASE {} WITH IS_TEMPLATE false").format(sql.Identifier(name)))
    conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name)))


@pytest.fixture(scope="session")
def database_url() -> Iterator[str]:
    """A fresh database with every migration applied; dropped after the session."""
    name = f"uam_test_{os.getpid()}"
    url = create_database(name)
    yield url
    drop_database(name)


@pytest.fixture(scope="session")
def dc_doc() -> dict:
    return json.loads(DC_SCENARIO.read_text())


def make_settings(url: str, **worker: object):
    from app.settings import DatabaseSettings, Settings, WorkerSettings

    return Settings(database=DatabaseSettings(url=url), worker=WorkerSettings(**worker))


def reset_database(url: str, dc_doc: dict) -> None:
    """Empty every service table and load the DC airspace."""
    from app.bootstrap import build
    from app.services.airspace.importing import import_airspace

    tables = [t.strip() for t in SERVICE_TABLES.split(",")]
    with psycopg.connect(url, autocommit=True) as conn:
        # only the tables that hold rows, by DELETE with the foreign-key triggers off (every referencing
        # table is in the list): the same empty tables as TRUNCATE ... CASCADE, several times faster
        probe = " UNION ALL ".join(f"(SELECT '{t}' FROM {t} LIMIT 1)" for t in tables)
        full = [row[0] for row in conn.execute(probe)]
        with conn.transaction():
            conn.execute("SET LOCAL session_replication_role = replica")
            for table in full:
                conn.execute(f"DELETE FROM {table}")
    c = build(make_settings(url))
    try:
        import_airspace(c.ctx, dc_doc)
    finally:
        c.close()


@pytest.fixture
def fresh_db(database_url: str, dc_doc: dict) -> str:
    """The session database, emptied, with the DC airspace loaded."""
    reset_database(database_url, dc_doc)
    return database_url


@pytest.fixture
def container(fresh_db: str):
    from app.bootstrap import build

    c = build(make_settings(fresh_db))
    yield c
    c.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Processes:
    """Real ``python -m app serve`` / ``worker`` processes on the test database, stopped at teardown."""

    def __init__(self, url: str, tmp: Path) -> None:
        self.url = url
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []

    def _env(self, **extra: str) -> dict[str, str]:
        env = {**os.environ, "DATABASE_URL": self.url, "PYTHONPATH": str(REPO)}
        env.update(extra)
        return env

    def api(self, port: int | None = None, **env: str) -> str:
        port = port or free_port()
        log = open(self.tmp / f"api-{port}.log", "w")  # noqa: SIM115 (closed with the process)
        p = subprocess.Popen(
            [sys.executable, "-m", "app", "serve", "--port", str(port), "--log-level", "warning"],
            env=self._env(**env),
            cwd=REPO,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        self.procs.append(p)
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 180  # a start-up bound (imports), generous for a loaded machine
        while time.monotonic() < deadline:
            assert p.poll() is None, f"API exited: {(self.tmp / f'api-{port}.log').read_text()[-2000:]}"
            try:
                if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                    return base
            except httpx.HTTPError:
                time.sleep(0.2)
        raise AssertionError("API did not start")

    def worker(self, **env: str) -> subprocess.Popen:
        log = open(self.tmp / f"worker-{len(self.procs)}.log", "w")  # noqa: SIM115
        settings = {
            "WORKER_HEARTBEAT_S": "1",
            "WORKER_JANITOR_INTERVAL_S": "1",
            "WORKER_METRICS_PORT": "0",
            **env,
        }
        p = subprocess.Popen(
            [sys.executable, "-m", "app", "worker"],
            env=self._env(**settings),
            cwd=REPO,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        self.procs.append(p)
        return p

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def processes(fresh_db: str, tmp_path: Path) -> Iterator[Processes]:
    procs = Processes(fresh_db, tmp_path)
    yield procs
    procs.stop()
