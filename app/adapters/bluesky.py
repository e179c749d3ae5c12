"""The :class:`~app.domain.contracts.simulation.Simulator` implementation around headless BlueSky.

BlueSky keeps its whole simulation in module-level singletons (``bs.traf``, ``bs.sim``) and takes
~5 s to initialise, so each worker *process* initialises it once (``bs.init(mode="sim",
detached=True)``, working directory in the cache directory, stdout silenced) and then serves any number
of runs, calling ``bs.sim.reset()`` between them. One run flies every job it is given at once (one
fleet of ``aircraft`` per job): BlueSky's cost per step is nearly independent of the number of aircraft.

The engine itself (:class:`~app.adapters.bluesky_engine.Engine`: routes, teleports, recording, its
measured hot paths) is in :mod:`app.adapters.bluesky_engine`. This module is the client: worker
processes behind pipes, implementing ``simulate`` and the streaming ``simulate_iter`` of the port.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import sys
import time
import traceback
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from app.adapters.bluesky_engine import Engine, Payload
from app.adapters.bluesky_engine import SimulatorError as SimulatorError
from app.domain.contracts.simulation import SimulationJob, Traces


def default_cache_dir() -> Path:
    """``$UAM_CACHE_DIR`` or ``~/.cache/uam-bluesky``: BlueSky's working directory (config, nav cache)."""
    env = os.environ.get("UAM_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "uam-bluesky"


def _worker_main(conn: Any, workdir: str) -> None:
    """Worker process: silence stdout, initialise BlueSky once, then serve simulate requests."""
    sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - for the life of the process
    try:
        engine = Engine(Path(workdir))
    except Exception:  # pragma: no cover - reported to the parent
        conn.send(("error", traceback.format_exc()))
        return
    conn.send(("ready", None))
    while True:
        try:
            msg, payload = conn.recv()
        except EOFError:
            return
        if msg == "close":
            return
        try:
            cpu0 = time.process_time()
            engine.simulate(payload, on_done=lambda i, tr: conn.send(("partial", (i, tr))))
            conn.send(("ok", time.process_time() - cpu0))
        except Exception as exc:
            conn.send(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))


class BlueSkySimulator:
    """Simulator port implementation: ``processes`` worker processes, each with BlueSky initialised once.

    ``simulate(jobs)`` splits the jobs over the workers (each flies its share in one run) and returns
    their traces in order. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, processes: int = 1, cache_dir: Path | None = None) -> None:
        if processes < 1:
            raise ValueError("processes must be >= 1")
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        ctx = mp.get_context("spawn")
        self._workers: list[tuple[Any, Any]] = []
        self._ready = False
        self.last_cpu_s = 0.0  # CPU seconds of the busiest worker in the last simulate() call
        for w in range(processes):
            parent, child = ctx.Pipe()
            # Separate working directories: BlueSky writes its config and nav cache there.
            wd = self.cache_dir / f"worker-{w}"
            proc = ctx.Process(target=_worker_main, args=(child, str(wd)), daemon=True, name=f"bluesky-{w}")
            proc.start()
            child.close()
            self._workers.append((proc, parent))

    @property
    def processes(self) -> int:
        return len(self._workers)

    def wait_ready(self) -> None:
        """Block until every worker has initialised BlueSky."""
        if self._ready:
            return
        for proc, conn in self._workers:
            msg, detail = self._recv(proc, conn)
            if msg != "ready":
                raise SimulatorError(f"BlueSky worker failed to start: {detail}")
        self._ready = True

    def simulate(self, jobs: Sequence[SimulationJob]) -> list[Traces]:
        out: list[Traces | None] = [None] * len(jobs)
        for i, tr in self.simulate_iter(jobs):
            out[i] = tr
        return [t for t in out if t is not None]

    def simulate_iter(self, jobs: Sequence[SimulationJob]) -> Iterator[tuple[int, Traces]]:
        """Yield (job index, traces) as each job finishes (shortest routes first), so that fitting
        can overlap the rest of the run. Raises :class:`SimulatorError` if a worker fails."""
        if not jobs:
            return
        self.wait_ready()
        shares: list[list[int]] = [[] for _ in self._workers]
        for i in range(len(jobs)):
            shares[i % len(self._workers)].append(i)
        busy = []
        for (proc, conn), share in zip(self._workers, shares, strict=True):
            if share:
                conn.send(("simulate", [Payload.of(jobs[i]) for i in share]))
                busy.append((proc, conn, share))
        self.last_cpu_s = 0.0
        errors: list[str] = []
        pending = list(busy)
        try:
            yield from self._stream(pending, errors)
        finally:
            # A consumer that stops early must not leave messages for the next call: drain them.
            for proc, conn, _ in pending:
                while True:
                    msg, _result = self._recv(proc, conn)
                    if msg != "partial":
                        break
        if errors:
            raise SimulatorError(errors[0].strip().splitlines()[0] if errors[0].strip() else "worker error")

    def _stream(self, pending: list, errors: list[str]) -> Iterator[tuple[int, Traces]]:
        while pending:
            for item in list(pending):
                proc, conn, share = item
                if not conn.poll(0.05):
                    if not proc.is_alive():
                        raise SimulatorError(f"BlueSky worker {proc.name} died (exit code {proc.exitcode})")
                    continue
                msg, result = self._recv(proc, conn)
                if msg == "partial":
                    k, tr = result
                    yield share[k], tr
                    continue
                pending.remove(item)
                if msg == "ok":
                    self.last_cpu_s = max(self.last_cpu_s, float(result))
                else:
                    errors.append(str(result))

    def _recv(self, proc: Any, conn: Any) -> tuple[str, Any]:
        while not conn.poll(1.0):
            if not proc.is_alive():
                raise SimulatorError(f"BlueSky worker {proc.name} died (exit code {proc.exitcode})")
        try:
            return conn.recv()
        except EOFError as exc:
            raise SimulatorError(f"BlueSky worker {proc.name} closed its pipe") from exc

    def close(self) -> None:
        for _proc, conn in self._workers:
            with contextlib.suppress(OSError, BrokenPipeError):
                conn.send(("close", None))
        for proc, conn in self._workers:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=5)
            conn.close()
        self._workers = []

    def __enter__(self) -> BlueSkySimulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        with contextlib.suppress(Exception):
            if self._workers:
                self.close()
