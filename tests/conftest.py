"""Shared fixtures: a throwaway PostGIS database per test session (migrated to head), service
containers on it, the DC scenario, and helpers that run real API / worker processes.

The database server comes from ``DATABASE_URL`` (default postgresql://postgres@127.0.0.1:5432/uam); the
session creates ``uam_test_<pid>`` next to it and drops it at the end.
"""

from __future__ import annotations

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


@pytest.fixture(scope="session")
def database_url() -> Iterator[str]:
    """A fresh database with every migration applied; dropped after the session."""
    from app.adapters.db.migrate import upgrade_to_head
    from app.settings import DatabaseSettings

    name = f"uam_test_{os.getpid()}"
    admin = _with_db(_admin_url(), "postgres")
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name)))
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
    url = _with_db(_admin_url(), name)
    upgrade_to_head(DatabaseSettings(url=url).sqlalchemy_url)
    yield url
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name)))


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

    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute(f"TRUNCATE {SERVICE_TABLES} CASCADE")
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
        deadline = time.monotonic() + 60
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
