"""The processes of a metro-day run (:mod:`benchmarks.metro_day`): a throwaway service (one API, N
workers) restartable one by one, the faults it injects, and each process's RSS and CPU from /proc."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

from benchmarks.local_service import _free_port

REPO = Path(__file__).resolve().parents[1]


class Service:
    """The processes of a throwaway service (API and workers), restartable one by one."""

    def __init__(self, db: str, workers: int, settings: dict[str, str]) -> None:
        import psycopg
        from psycopg import sql

        self.admin = os.environ.get("DATABASE_URL", "postgresql://postgres@127.0.0.1:5432/uam").rpartition(
            "/"
        )[0]
        self.db = db
        self.url = f"{self.admin}/{db}"
        with psycopg.connect(f"{self.admin}/postgres", autocommit=True) as conn:
            conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(db)))
            conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(db)))
        self.env = {
            **os.environ,
            "DATABASE_URL": self.url,
            "AUTH_MODE": "none",
            "PYTHONPATH": str(REPO),
            **settings,
        }
        self.logs = Path(tempfile.mkdtemp(prefix=f"{db}-"))
        subprocess.run(
            [sys.executable, "-m", "app", "migrate"], cwd=REPO, env=self.env, check=True, capture_output=True
        )
        self.port = _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.procs: dict[str, subprocess.Popen] = {}
        self.start("api")
        for k in range(workers):
            self.start(f"worker-{k}")
        self.wait_ready(120)

    def start(self, name: str) -> None:
        cmd = (
            [sys.executable, "-m", "app", "serve", "--port", str(self.port), "--log-level", "warning"]
            if name == "api"
            else [sys.executable, "-m", "app", "worker"]
        )
        log = open(self.logs / f"{name}.log", "a")  # noqa: SIM115 - closed with the process
        self.procs[name] = subprocess.Popen(cmd, cwd=REPO, env=self.env, stdout=log, stderr=subprocess.STDOUT)

    def kill(self, name: str) -> None:
        p = self.procs[name]
        p.send_signal(signal.SIGKILL)
        p.wait()

    def wait_ready(self, timeout_s: float) -> float:
        """Seconds until /readyz answers 200."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            try:
                if httpx.get(f"{self.base}/readyz", timeout=2).status_code == 200:
                    return time.monotonic() - t0
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"the service did not answer within {timeout_s:g} s; logs in {self.logs}")

    def stop(self) -> None:
        import psycopg
        from psycopg import sql

        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        if getattr(self, "keep_db", False):
            print(f"database {self.db} kept")
            return
        try:
            with psycopg.connect(f"{self.admin}/postgres", autocommit=True) as conn:
                conn.execute(
                    sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(self.db))
                )
        except psycopg.Error:
            pass


class ProcStats:
    """RSS (MB) and CPU share (% of one core) of a process and its descendants (a worker's BlueSky
    processes) since the last call, from /proc."""

    def __init__(self) -> None:
        self.last: dict[int, tuple[float, float]] = {}

    @staticmethod
    def _tree(pid: int) -> list[int]:
        parents: dict[int, list[int]] = {}
        for d in Path("/proc").iterdir():
            if d.name.isdigit():
                with contextlib.suppress(OSError, IndexError, ValueError):
                    ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
                    parents.setdefault(ppid, []).append(int(d.name))
        out, todo = [], [pid]
        while todo:
            p = todo.pop()
            out.append(p)
            todo.extend(parents.get(p, []))
        return out

    def sample(self, pid: int) -> tuple[float, float]:
        rss = cpu = 0.0
        page, tck = os.sysconf("SC_PAGE_SIZE"), os.sysconf("SC_CLK_TCK")
        for p in self._tree(pid):
            try:
                stat = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
                rss += int(Path(f"/proc/{p}/statm").read_text().split()[1]) * page / 1e6
            except (OSError, IndexError):
                continue
            cpu += (int(stat[11]) + int(stat[12])) / tck
        if rss == 0.0:
            return math.nan, math.nan
        now = time.monotonic()
        prev = self.last.get(pid)
        self.last[pid] = (now, cpu)
        return rss, (100.0 * (cpu - prev[1]) / (now - prev[0]) if prev else math.nan)


def inject(svc: Service, what: str) -> str:
    """One fault; returns what happened and how long the service took to answer again."""
    t = time.monotonic()
    if what == "worker":
        name = next(n for n in svc.procs if n.startswith("worker"))
        svc.kill(name)
        svc.start(name)
        svc.wait_ready(120)
        return f"SIGKILL {name} (restarted); the API answering {time.monotonic() - t:.1f} s after"
    if what == "api":
        svc.kill("api")
        svc.start("api")
        svc.wait_ready(120)
        return f"SIGKILL api (restarted); answering again {time.monotonic() - t:.1f} s after the kill"
    cmd = ["pg_ctlcluster", "--skip-systemctl-redirect", "15", "main", "restart"]
    subprocess.run(cmd, check=False, capture_output=True)
    svc.wait_ready(120)
    return f"PostgreSQL restarted; the service answering again {time.monotonic() - t:.1f} s after"
