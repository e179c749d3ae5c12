"""A throwaway local service for the benchmarks: a fresh database, ``python -m app serve`` and workers.

Used by ``--start-service`` of the benchmarks and by ``make report`` when results are missing. The
database ``NAME`` is created next to ``DATABASE_URL`` (default postgresql://postgres@127.0.0.1:5432/uam),
migrated, and dropped again at the end. Authentication is off (``AUTH_MODE=none``), on loopback only.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def local_service(
    name: str = "uam_bench_local", workers: int = 1, env: dict[str, str] | None = None
) -> Iterator[str]:
    """Yield the base URL of an API (and ``workers`` contract workers) on a fresh database ``name``."""
    import psycopg
    from psycopg import sql

    admin = os.environ.get("DATABASE_URL", "postgresql://postgres@127.0.0.1:5432/uam").rpartition("/")[0]
    with psycopg.connect(f"{admin}/postgres", autocommit=True) as conn:
        conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name)))
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
    url = f"{admin}/{name}"
    full_env = {
        **os.environ,
        "DATABASE_URL": url,
        "AUTH_MODE": "none",
        "PYTHONPATH": str(REPO),
        **(env or {}),
    }
    logs = Path(tempfile.mkdtemp(prefix=f"{name}-"))
    subprocess.run(
        [sys.executable, "-m", "app", "migrate"], cwd=REPO, env=full_env, check=True, capture_output=True
    )
    port = _free_port()
    procs = []
    try:
        api_log = open(logs / "api.log", "w")  # noqa: SIM115 - closed with the process
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "app", "serve", "--port", str(port), "--log-level", "warning"],
                cwd=REPO,
                env=full_env,
                stdout=api_log,
                stderr=subprocess.STDOUT,
            )
        )
        for k in range(workers):
            log = open(logs / f"worker-{k}.log", "w")  # noqa: SIM115
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "app", "worker"],
                    cwd=REPO,
                    env=full_env,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
            )
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 90
        while True:
            if procs[0].poll() is not None:
                raise RuntimeError(f"the API exited; see {logs / 'api.log'}")
            try:
                if httpx.get(f"{base}/readyz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"the service did not get ready; logs in {logs}")
            time.sleep(0.5)
        print(f"local service at {base} (database {name}, logs {logs})", file=sys.stderr)
        yield base
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        with contextlib.suppress(Exception), psycopg.connect(f"{admin}/postgres", autocommit=True) as conn:
            conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name)))
