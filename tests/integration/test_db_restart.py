"""Fault: PostgreSQL stopped and restarted under load, on a private PostgreSQL server.

The test runs its own PostgreSQL 15 instance (initdb into a temporary folder, its own port), so that
stopping it disturbs no one else. An API process and a worker run against it; two contracts are
accepted; then, while clients keep calling, the server is stopped: the API answers 503 problem+json
(no 500, no hang); the server is started again: the same API process answers normally again, the
accepted contracts are all still there, and a new intent is accepted.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import httpx
import psycopg
import pytest

from app.api.auth import AuthSettings, mint_dev_token
from tests.conftest import Processes, free_port, reset_database

pytestmark = [pytest.mark.db, pytest.mark.bluesky]

PG_BIN = Path("/usr/lib/postgresql/15/bin")
HOUR = 3600.0
T0 = math.floor(time.time() / HOUR) * HOUR + 2 * 86400.0


def iso(t: float) -> str:
    from app.domain.volume4d import f3548_time

    return f3548_time(t)["value"]


def as_postgres(*args: str) -> subprocess.CompletedProcess:
    cmd = list(args) if os.geteuid() != 0 else ["runuser", "-u", "postgres", "--", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


class PrivatePostgres:
    def __init__(self) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="uam-pg-", dir="/tmp"))
        self.data = self.dir / "data"
        self.port = free_port()
        if os.geteuid() == 0:
            shutil.chown(self.dir, "postgres", "postgres")
        r = as_postgres(
            str(PG_BIN / "initdb"), "-D", str(self.data), "-U", "postgres", "--auth=trust", "-E", "UTF8"
        )
        assert r.returncode == 0, r.stderr
        self.start()

    @property
    def url(self) -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}/uam"

    def _ctl(self, *args: str) -> None:
        opts = f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1"
        r = as_postgres(
            str(PG_BIN / "pg_ctl"), "-D", str(self.data), "-l", str(self.dir / "log"), "-o", opts, "-w", *args
        )
        assert r.returncode == 0, (r.stdout, r.stderr)

    def start(self) -> None:
        self._ctl("start")

    def stop(self) -> None:
        self._ctl("stop", "-m", "fast")

    def destroy(self) -> None:
        with contextlib.suppress(AssertionError):  # already stopped
            self._ctl("stop", "-m", "immediate")
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def private_pg(dc_doc):
    from app.adapters.db.migrate import upgrade_to_head
    from app.settings import DatabaseSettings

    if not (PG_BIN / "initdb").exists():
        pytest.fail(f"PostgreSQL 15 server binaries not found in {PG_BIN}")
    pg = PrivatePostgres()
    try:
        with psycopg.connect(f"postgresql://postgres@127.0.0.1:{pg.port}/postgres", autocommit=True) as conn:
            conn.execute("CREATE DATABASE uam")
        upgrade_to_head(DatabaseSettings(url=pg.url).sqlalchemy_url)
        reset_database(pg.url, dc_doc)
        yield pg
    finally:
        pg.destroy()


def test_api_answers_503_while_the_database_is_down_and_recovers_without_restart(private_pg, tmp_path):
    keys = tmp_path / "keys"
    auth = AuthSettings(mode="dev", dev_key_dir=keys)
    env = {"AUTH_MODE": "dev", "AUTH_DEV_KEY_DIR": str(keys), "DATABASE_CONNECT_TIMEOUT_S": "2"}
    hdr = {"Authorization": f"Bearer {mint_dev_token(auth, 'alice')}"}
    procs = Processes(private_pg.url, tmp_path)
    try:
        base = procs.api(**env)
        procs.worker(**env)

        def trip(o: str, d: str, offset: float) -> dict:
            return {
                "origin": o,
                "destination": d,
                "earliest_departure": iso(T0 + offset),
                "latest_departure": iso(T0 + offset + 300),
                "cruise_speed_mps": 15,
                "monte_carlo": {"aircraft": 5, "seed": 3},
            }

        accepted = []
        for o, d, off in (("0", "2", 0.0), ("3", "6", 600.0)):
            r = httpx.post(
                f"{base}/operations",
                params={"wait": "true", "timeout": 300},
                json=trip(o, d, off),
                headers=hdr,
                timeout=360,
            )
            assert r.status_code == 201 and r.json()["state"] == "Accepted", r.text
            accepted.append(r.json())
        contracts = {
            op["id"]: httpx.get(f"{base}/operations/{op['id']}/contract", headers=hdr, timeout=30).json()
            for op in accepted
        }

        # clients keep reading while the database goes away and comes back
        seen: Counter = Counter()
        bad: list[str] = []
        stop = threading.Event()

        def client() -> None:
            with httpx.Client(timeout=30, headers=hdr) as http:
                while not stop.is_set():
                    try:
                        r = http.get(f"{base}/operations", params={"limit": 10})
                    except httpx.HTTPError as exc:
                        bad.append(f"{type(exc).__name__}")
                        continue
                    seen[r.status_code] += 1
                    if r.status_code not in (200, 503):
                        bad.append(f"{r.status_code}: {r.text[:200]}")
                    time.sleep(0.05)

        threads = [threading.Thread(target=client) for _ in range(4)]
        for t in threads:
            t.start()
        time.sleep(1.0)
        private_pg.stop()
        t_down = time.monotonic()
        down = httpx.get(f"{base}/operations/{accepted[0]['id']}", headers=hdr, timeout=30)
        assert down.status_code == 503, down.text
        assert down.headers["content-type"].startswith("application/problem+json")
        assert down.headers.get("retry-after")
        post_down = httpx.post(f"{base}/operations", json=trip("4", "9", 1200.0), headers=hdr, timeout=30)
        assert post_down.status_code == 503, post_down.text
        assert time.monotonic() - t_down < 30  # answered, not hung
        time.sleep(3.0)
        private_pg.start()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if httpx.get(f"{base}/operations", headers=hdr, timeout=30).status_code == 200:
                break
            time.sleep(0.5)
        time.sleep(1.0)
        stop.set()
        for t in threads:
            t.join(timeout=60)
        assert not bad, bad[:5]
        assert seen[503] > 0 and seen[200] > 0

        # the same API process serves again; nothing accepted was lost
        for op in accepted:
            again = httpx.get(f"{base}/operations/{op['id']}", headers=hdr, timeout=30).json()
            assert again["state"] == "Accepted" and again["ovn"] == op["ovn"]
            c = httpx.get(f"{base}/operations/{op['id']}/contract", headers=hdr, timeout=30).json()
            assert c["features"] == contracts[op["id"]]["features"]
        r = httpx.post(
            f"{base}/operations",
            params={"wait": "true", "timeout": 300},
            json=trip("4", "9", 1200.0),
            headers=hdr,
            timeout=360,
        )
        assert r.status_code in (201, 202), r.text
        op = r.json()
        deadline = time.monotonic() + 300
        while op["state"] == "Planned" and time.monotonic() < deadline:
            time.sleep(1.0)
            op = httpx.get(f"{base}/operations/{op['id']}", headers=hdr, timeout=30).json()
        assert op["state"] == "Accepted", op
    finally:
        procs.stop()
