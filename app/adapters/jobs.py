"""procrastinate: the contract task and the worker loop (no use case here: they are injected).

Jobs are enqueued by the API inside its own transaction (``JobRepository.defer`` calls procrastinate's
SQL function); this module only *runs* them. The composition root (:func:`app.bootstrap.run_worker`)
says what the task does (``decide``) and what else runs beside the worker: a janitor loop that retries
the jobs of dead workers (no heartbeat for ``WORKER_STALLED_AFTER_S``) and then runs ``janitor_round``
(reject operations whose contract cannot be decided, move silent flights on), and any ``background``
loops (the F3548 outbox).
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
from collections.abc import Callable, Coroutine, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any
from uuid import UUID

import procrastinate
import psycopg
import sqlalchemy.exc

from app.observability.context import bound
from app.services.records.operations import CONTRACT_TASK
from app.settings import Settings, WorkerSettings

log = logging.getLogger(__name__)

Decide = Callable[[UUID, int], str | None]  # (operation id, attempt) -> final state, None: nothing to do
#: a job that failed on one of these (the database went away under it) is run again, not failed
TRANSIENT_DB_ERRORS = (
    sqlalchemy.exc.OperationalError,
    sqlalchemy.exc.InterfaceError,
    psycopg.OperationalError,
)
RETRY_WAIT_S = 5
Background = Callable[[], Coroutine[Any, Any, None]]


def make_app(settings: Settings, decide: Decide) -> procrastinate.App:
    """The procrastinate app with the contract task, which calls ``decide`` for its operation."""
    app = procrastinate.App(connector=procrastinate.PsycopgConnector(conninfo=settings.database.url))

    # A job the database dropped (a restart, a fail-over) is retried after RETRY_WAIT_S, up to
    # WORKER_MAX_ATTEMPTS attempts in all; any other error fails it (and the janitor rejects its operation).
    retry = procrastinate.RetryStrategy(
        max_attempts=settings.worker.max_attempts, wait=RETRY_WAIT_S, retry_exceptions=TRANSIENT_DB_ERRORS
    )

    @app.task(name=CONTRACT_TASK, queue=settings.worker.queue, pass_context=True, retry=retry)
    def generate_contract(
        context: procrastinate.JobContext, operation_id: str, request_id: str | None = None
    ) -> str | None:
        job = context.job
        with bound(request=request_id, operation=operation_id, job=job.id):  # on each log line of the job
            log.info("job %s: operation %s (attempt %d)", job.id, operation_id, job.attempts)
            return decide(UUID(operation_id), job.attempts)

    return app


def worker_concurrency(w: WorkerSettings) -> int:
    """Jobs run at once: 1 unbatched, else twice ``batch_size`` (one batch flies, one is fitted)."""
    return 1 if w.batch_size <= 1 else 2 * w.batch_size


async def janitor(
    app: procrastinate.App, w: WorkerSettings, janitor_round: Callable[[], dict[str, int]]
) -> None:
    """Every ``janitor_interval_s``: retry stalled jobs, then ``janitor_round`` (in a thread), which says
    how many of what it changed (logged when any)."""
    while True:
        await asyncio.sleep(w.janitor_interval_s)
        try:
            for job in await app.job_manager.get_stalled_jobs(
                queue=w.queue, seconds_since_heartbeat=w.stalled_after_s
            ):
                log.warning("job %s stalled (its worker stopped heart-beating): retrying", job.id)
                try:
                    await app.job_manager.retry_job(job)
                except Exception as exc:  # another janitor may have retried it first
                    log.info("job %s: retry skipped (%s)", job.id, exc)
            done = await asyncio.to_thread(janitor_round)
            if any(done.values()):
                log.warning("janitor: %s", ", ".join(f"{n} {what}" for what, n in done.items() if n))
        except Exception:
            log.exception("janitor round failed (will retry)")


async def run_worker(
    app: procrastinate.App,
    w: WorkerSettings,
    janitor_round: Callable[[], dict[str, int]],
    background: Sequence[Background] = (),
) -> None:
    """Run the worker with the janitor and ``background`` loops until a signal: one job at a time, or
    with ``WORKER_BATCH_SIZE`` > 1 twice that many at once (each sync task in its own thread of the
    loop's default executor, sized for them), so that one batch is fitted and committed while the next
    flies (:mod:`app.adapters.batching`)."""
    concurrency = worker_concurrency(w)
    asyncio.get_running_loop().set_default_executor(
        ThreadPoolExecutor(max_workers=concurrency + 2, thread_name_prefix="contract-job")
    )
    async with app.open_async():
        tasks = [asyncio.create_task(janitor(app, w, janitor_round))]
        tasks += [asyncio.create_task(loop()) for loop in background]
        try:
            await app.run_worker_async(
                queues=[w.queue],
                name=f"{socket.gethostname()}:{os.getpid()}",
                concurrency=concurrency,
                update_heartbeat_interval=w.heartbeat_s,
                stalled_worker_timeout=w.stalled_after_s,
                shutdown_graceful_timeout=w.shutdown_timeout_s,
                install_signal_handlers=True,
            )
        finally:
            for task in tasks:
                task.cancel()
