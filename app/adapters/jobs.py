"""procrastinate: the contract task and the worker process (thin: the work is in app.services).

Jobs are enqueued by the API inside its own transaction (``JobRepository.defer`` calls procrastinate's
SQL function); this module only *runs* them. One BlueSky simulator is started per worker process and
reused for every job. A janitor loop beside the worker retries the jobs of dead workers (no heartbeat
for ``WORKER_STALLED_AFTER_S``) and rejects operations whose contract cannot be decided.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
from typing import Any
from uuid import UUID

import procrastinate

from app.services.context import CONTRACT_TASK
from app.settings import Settings

log = logging.getLogger(__name__)


def make_app(settings: Settings, runtime: dict[str, Any] | None = None) -> procrastinate.App:
    """The procrastinate app with the contract task; ``runtime`` holds the container and simulator."""
    app = procrastinate.App(connector=procrastinate.PsycopgConnector(conninfo=settings.database.url))
    runtime = runtime if runtime is not None else {}

    @app.task(name=CONTRACT_TASK, queue=settings.worker.queue, pass_context=True)
    def generate_contract(context: procrastinate.JobContext, operation_id: str) -> str | None:
        from app.services.generate_contract import generate_contract as use_case

        job = context.job
        log.info("job %s: operation %s (attempt %d)", job.id, operation_id, job.attempts)
        state = use_case(
            runtime["container"].ctx, runtime["simulator"], UUID(operation_id), attempt=job.attempts
        )
        return None if state is None else state.value

    return app


async def _janitor(app: procrastinate.App, settings: Settings, runtime: dict[str, Any]) -> None:
    from app.services.maintenance import reject_stuck

    w = settings.worker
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
            n = await asyncio.to_thread(reject_stuck, runtime["container"].ctx)
            if n:
                log.warning("rejected %d stuck operation(s)", n)
        except Exception:
            log.exception("janitor round failed (will retry)")


async def _run(settings: Settings) -> None:
    from app.adapters.bluesky import BlueSkySimulator
    from app.adapters.outbox_worker import run_outbox
    from app.bootstrap import build

    container = build(settings)
    runtime: dict[str, Any] = {"container": container}
    app = make_app(settings, runtime)
    w = settings.worker
    try:
        with BlueSkySimulator(processes=w.bluesky_processes) as simulator:
            runtime["simulator"] = simulator
            async with app.open_async():
                janitor = asyncio.create_task(_janitor(app, settings, runtime))
                outbox = asyncio.create_task(run_outbox(container.engine, settings.uss, settings.auth))
                try:
                    await app.run_worker_async(
                        queues=[w.queue],
                        name=f"{socket.gethostname()}:{os.getpid()}",
                        concurrency=1,
                        update_heartbeat_interval=w.heartbeat_s,
                        stalled_worker_timeout=w.stalled_after_s,
                        shutdown_graceful_timeout=w.shutdown_timeout_s,
                        install_signal_handlers=True,
                    )
                finally:
                    janitor.cancel()
                    outbox.cancel()  # F3548 notifications (issue 5)
    finally:
        container.close()


def run_worker(settings: Settings) -> None:
    """Run one worker process until SIGINT/SIGTERM."""
    asyncio.run(_run(settings))
