"""Composition root shared by the API, the worker and the CLI: settings -> adapters -> use-case context.

The only module (with :mod:`app.cli`) that wires adapters to use cases: the API reaches the adapters
through it alone (import-linter contract), and the worker's task and loops are composed here.
"""

from __future__ import annotations

import asyncio
import logging
import os
import time
from dataclasses import dataclass
from functools import partial
from uuid import UUID

from sqlalchemy import Engine

from app.adapters.db.engine import make_engine
from app.adapters.db.event_listener import EventListener
from app.adapters.db.notify import wait_until
from app.adapters.db.partitions import Maintenance, maintain
from app.adapters.db.uow import UnitOfWork
from app.domain.contracts.simulation import Simulator
from app.services.airspace_view import AirspaceView
from app.services.context import NoMetrics, ServiceContext
from app.services.flight_planning.notices import on_foreign_intent
from app.services.process_ports import Metrics
from app.settings import Settings, load_settings

log = logging.getLogger(__name__)


@dataclass
class Container:
    """The process's long-lived objects. ``close()`` releases the connection pool."""

    settings: Settings
    engine: Engine
    ctx: ServiceContext
    events: EventListener | None = None  # operator events across replicas (LISTEN), for GET /events

    def close(self) -> None:
        if self.events is not None:
            self.events.close()
        if self.settings.observability.metrics_enabled:
            from app.adapters.metrics import close as close_metrics

            close_metrics()
        self.engine.dispose()


def build(settings: Settings | None = None, role: str = "api") -> Container:
    """The container: engine, unit-of-work factory, airspace view, decision waiter, and (unless
    ``METRICS_ENABLED=false``) the Prometheus metrics of a process of ``role`` ("api", "worker", "cli")."""
    settings = settings or load_settings()
    engine = make_engine(settings.database)
    metrics: Metrics = NoMetrics()
    if settings.observability.metrics_enabled:
        from app.adapters.metrics import install

        metrics = install(
            engine, role, settings.database.url, settings.worker.queue, settings.api.worker_alive_s
        )
    ctx = ServiceContext(
        uow=partial(UnitOfWork, engine),
        view=AirspaceView(settings.planning, metrics),
        settings=settings,
        wait_decided=partial(wait_until, settings.database),
        foreign_intent_observers=(on_foreign_intent,),
        metrics=metrics,
    )
    return Container(settings=settings, engine=engine, ctx=ctx, events=EventListener(settings.database))


def maintain_partitions(engine: Engine, settings: Settings, now: float | None = None) -> Maintenance:
    """The time partitions made ahead and those past ``RETENTION_DAYS`` dropped
    (:func:`app.adapters.db.partitions.maintain`); volumes get partitions over the whole plan horizon."""
    r = settings.retention
    day = 86400.0
    return maintain(
        engine,
        time.time() if now is None else now,
        length_s=r.partition_s,
        ahead_s=r.ahead_days * day,
        keep_s=r.days * day,
        volumes_ahead_s=max(r.ahead_days, settings.limits.max_plan_horizon_days + 1) * day,
        lock_timeout_s=r.lock_timeout_s,
    )


def lower_priority(level: int) -> int:
    """Run this process (and the children it starts later) at nice ``level`` at least; returns the level.

    A worker shares its machine with the API: at a higher nice level its CPU-bound simulations take
    what the API's answers leave. A process never raises its own priority here (a level below the
    current one is left alone)."""
    current = os.nice(0)
    if level > current:
        current = os.nice(level - current)
    return current


def run_worker(settings: Settings | None = None) -> None:
    """One contract worker process until SIGINT/SIGTERM: one BlueSky simulator reused for every job
    (shared by ``WORKER_BATCH_SIZE`` concurrent jobs per run through a
    :class:`~app.adapters.batching.BatchingSimulator`),
    the procrastinate task calling :func:`app.services.operations.contract_job.generate_contract`, the janitor
    (:func:`app.services.operations.janitor.reject_stuck`, operations past their end
    :func:`app.services.flight.past_end.end_past_their_end`, the gap monitor, and every
    ``RETENTION_INTERVAL_S`` the time partitions, :func:`maintain_partitions`), and the F3548 outbox
    loop."""
    from app.adapters import jobs
    from app.adapters import metrics as prometheus
    from app.adapters.batching import BatchingSimulator
    from app.adapters.bluesky import BlueSkySimulator
    from app.adapters.outbox_worker import run_outbox
    from app.adapters.thread_priority import ThreadPriority
    from app.domain.planning.warmup import warm_kernels
    from app.services.flight.gap_monitor import check_silent
    from app.services.flight.past_end import end_past_their_end
    from app.services.operations.contract_job import generate_contract
    from app.services.operations.janitor import reject_stuck

    container = build(settings, role="worker")
    conf, ctx = container.settings, container.ctx
    lower_priority(conf.worker.nice)  # before BlueSky starts: its processes inherit the level
    ctx.lock_priority = ThreadPriority(conf.worker.lock_nice)  # the lock holder at the API's priority
    warm_kernels()  # the planner's compiled kernels (the contract job's re-plans)
    obs = conf.observability
    target_file = None
    if obs.metrics_enabled:  # WORKER_METRICS_PORT (0: a free one, logged, and in METRICS_SD_DIR)
        _, target_file = prometheus.serve(
            obs.worker_metrics_host, obs.worker_metrics_port, obs.metrics_sd_dir
        )
    try:
        with BlueSkySimulator(processes=conf.worker.bluesky_processes) as bluesky:
            simulator: Simulator = bluesky
            if conf.worker.batch_size > 1:  # concurrent jobs share BlueSky runs
                simulator = BatchingSimulator(bluesky, conf.worker.batch_size, conf.worker.batch_window_s)

            def decide(operation_id: UUID, attempt: int) -> str | None:
                t0, outcome = time.perf_counter(), "error"
                try:
                    state = generate_contract(ctx, simulator, operation_id, attempt=attempt)
                    outcome = "none" if state is None else state.value
                finally:
                    prometheus.job_done(time.perf_counter() - t0, outcome)
                log.info("contract job done: %s", outcome)
                return None if state is None else state.value

            app = jobs.make_app(conf, decide)
            outbox = partial(run_outbox, container.engine, conf.uss, conf.auth)

            maintained = [0.0]  # when the partitions were last maintained (POSIX s)

            def janitor() -> dict[str, int]:  # stuck jobs, operations past their end, silent flights
                done = {"stuck operation(s) rejected": reject_stuck(ctx)}
                ended = end_past_their_end(ctx)
                done["operation(s) expired"] = ended["expired"]
                done["silent flight(s) ended after their contract"] = ended["silent_ended"]
                done["silent flight(s) changed"] = check_silent(ctx)
                if time.time() - maintained[0] >= conf.retention.interval_s:
                    maintained[0] = time.time()
                    kept = maintain_partitions(container.engine, conf)
                    done["partition(s) created"] = len(kept.created)
                    done["partition(s) dropped"] = len(kept.dropped)
                return done

            try:
                asyncio.run(jobs.run_worker(app, conf.worker, janitor, [outbox]))
            finally:
                if isinstance(simulator, BatchingSimulator):
                    simulator.close()  # the run in flight ends before BlueSky does
    finally:
        container.close()
        if target_file is not None:
            target_file.unlink(missing_ok=True)
