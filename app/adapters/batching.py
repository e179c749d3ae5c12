"""Contracts in batches: one simulator run flies the Monte-Carlo fleets of many concurrent callers.

BlueSky's cost per step barely grows with the number of aircraft, and it can run one simulation per
process, so a worker that decides several contracts at once should fly their fleets *together*.
:class:`BatchingSimulator` is the :class:`~app.domain.contracts.simulation.Simulator` port over another
simulator (the BlueSky one): every thread that calls :meth:`~BatchingSimulator.simulate_iter` (each
contract job, in its own procrastinate worker thread) hands in its jobs and waits; a flying thread
collects requests until none arrived for ``window_s`` (a burst of jobs taken from the queue at once
shares a run however long the burst takes to reach the simulator; at most ``max_batch`` requests, and
no longer than ``max_wait_s`` after the first), flies all their jobs in one run of the inner simulator
and streams each job's traces back to the thread that asked for it as soon as that job has finished.
Requests arriving while a run flies are collected for the next run. (A window counted from the first
request split 32 metro contracts started together into runs of 19 and 13: 64 threads take longer than
0.2 s to reach the simulator.) A contract's traces are the same bit for bit as when it flies alone
(BlueSky's state is per aircraft; each job draws from its own seeded stream; measured and tested), so
its fit and accuracy are too.

A failure in one contract fails only that one: when a shared run raises, every request whose traces
did not all arrive is flown again **alone**; one that fails alone gets the error, the others their
traces (identical to the shared run's: same draws, same engine).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

from app.domain.contracts.simulation import SimulationJob, Simulator, Traces

log = logging.getLogger(__name__)


@dataclass(eq=False)
class _Request:
    """One caller's jobs, the traces it was sent (job index -> True) and its inbox."""

    jobs: Sequence[SimulationJob]
    inbox: queue.SimpleQueue[tuple[int, Traces] | BaseException] = field(default_factory=queue.SimpleQueue)
    sent: set[int] = field(default_factory=set)

    def send(self, k: int, traces: Traces) -> None:
        if k not in self.sent:
            self.sent.add(k)
            self.inbox.put((k, traces))

    @property
    def complete(self) -> bool:
        return len(self.sent) == len(self.jobs)


class BatchingSimulator:
    """Simulator port: concurrent callers' jobs fly in shared runs of ``inner`` (module docstring).

    ``max_batch``: most requests (contracts) in one run; ``window_s``: a run waits for more requests
    until none arrived for this long (seconds); ``max_wait_s``: but no longer than this after it began
    waiting (default ``10 x window_s``). Thread-safe; one flying thread, started on first use. ``runs``
    counts the shared runs and ``sizes`` keeps each run's number of requests (for tests and logs).
    """

    def __init__(
        self, inner: Simulator, max_batch: int, window_s: float = 0.2, max_wait_s: float | None = None
    ) -> None:
        if max_batch < 1:
            raise ValueError("max_batch must be >= 1")
        if window_s < 0:
            raise ValueError("window_s must be >= 0")
        self.inner = inner
        self.max_batch = int(max_batch)
        self.window_s = float(window_s)
        self.max_wait_s = 10.0 * self.window_s if max_wait_s is None else float(max_wait_s)
        if self.max_wait_s < self.window_s:
            raise ValueError("max_wait_s must be >= window_s")
        self.sizes: list[int] = []
        self._pending: list[_Request] = []
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False

    @property
    def runs(self) -> int:
        return len(self.sizes)

    def simulate(self, jobs: Sequence[SimulationJob]) -> list[Traces]:
        out: list[Traces | None] = [None] * len(jobs)
        for k, tr in self.simulate_iter(jobs):
            out[k] = tr
        return [t for t in out if t is not None]

    def simulate_iter(self, jobs: Sequence[SimulationJob]) -> Iterator[tuple[int, Traces]]:
        """Yield (job index, traces) of ``jobs`` as each finishes in the shared run it joins."""
        if not jobs:
            return
        req = _Request(list(jobs))
        with self._cv:
            if self._closed:
                raise RuntimeError("the batching simulator is closed")
            self._pending.append(req)
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._fly_forever, name="contract-batches", daemon=True
                )
                self._thread.start()
            self._cv.notify_all()
        for _ in range(len(req.jobs)):
            item = req.inbox.get()
            if isinstance(item, BaseException):
                raise item
            yield item

    def close(self) -> None:
        """Stop the flying thread once the pending requests are flown (the inner simulator stays open)."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
            thread = self._thread
        if thread is not None:
            thread.join()

    # -- the flying thread --

    def _next_batch(self) -> list[_Request] | None:
        with self._cv:
            while not self._pending and not self._closed:
                self._cv.wait()
            if not self._pending:
                return None
            now = time.monotonic()
            cap = now + self.max_wait_s
            deadline = min(now + self.window_s, cap)
            seen = len(self._pending)
            while len(self._pending) < self.max_batch and not self._closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cv.wait(left)
                if len(self._pending) > seen:  # another request: wait a window for the next one
                    seen = len(self._pending)
                    deadline = min(time.monotonic() + self.window_s, cap)
            batch, self._pending = self._pending[: self.max_batch], self._pending[self.max_batch :]
            return batch

    def _fly_forever(self) -> None:
        while (batch := self._next_batch()) is not None:
            self.sizes.append(len(batch))
            try:
                self._fly(batch)
            except BaseException as exc:  # pragma: no cover - _fly reports to every request itself
                for req in batch:
                    req.inbox.put(exc)

    def _fly(self, batch: list[_Request]) -> None:
        """One shared run of every request's jobs; on an error, the unfinished requests fly alone."""
        owners = [(req, k) for req in batch for k in range(len(req.jobs))]
        try:
            for i, tr in self.inner.simulate_iter([req.jobs[k] for req, k in owners]):
                req, k = owners[i]
                req.send(k, tr)
            return
        except Exception as exc:
            unfinished = [req for req in batch if not req.complete]
            if len(batch) == 1:
                batch[0].inbox.put(exc)
                return
            log.warning(
                "a shared run of %d contract(s) failed (%s): flying %d alone",
                len(batch),
                exc,
                len(unfinished),
            )
        for req in unfinished:
            try:
                for k, tr in self.inner.simulate_iter(req.jobs):
                    req.send(k, tr)
            except Exception as exc:
                req.inbox.put(exc)
