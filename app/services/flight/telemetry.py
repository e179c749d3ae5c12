"""Telemetry ingest and conformance monitoring of operations in flight (Activated, Nonconforming, Contingent).

:func:`ingest` takes one batch of position reports (WGS84 lon/lat degrees, metres W84, POSIX seconds)
of one operation, in one transaction: the batch is validated whole (any bad report: 422 and nothing is
stored), checked against the contract's promise (:mod:`app.domain.flight.conformance`), stored (idempotent on
(operation, time): a retried batch is stored once), and the monitor's state change, if any, is applied
by :mod:`app.services.flight.off_nominal` in the same transaction (off-nominal volumes, outbox notifications,
operator event). The hot path (no state change) takes only the operation's row lock; a state change
re-runs the batch under the airspace lock (airspace lock first, then the row, like every other writer).

The janitor's gap monitor is :mod:`app.services.flight.gap_monitor`.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, fields
from uuid import UUID

import numpy as np

from app.domain.flight.conformance import Check, Reports, Violation, check_reports
from app.domain.flight.conformance import ConformanceSettings as MonitorSettings
from app.domain.flight.states import FlightState, reason_for, run_batch
from app.domain.geo import LocalFrame
from app.services.context import ServiceContext
from app.services.errors import Conflict, InvalidInput, NotFound, NotManager, ServiceError
from app.services.flight import off_nominal
from app.services.flight.promise import PROMISES, Promise
from app.services.ports import UnitOfWork
from app.services.records.flight import FlightStatus, PositionReport, TelemetryRecord
from app.services.records.operations import OperationRecord, OperationState
from app.settings import ConformanceSettings

IN_FLIGHT = (OperationState.ACTIVATED, OperationState.NONCONFORMING, OperationState.CONTINGENT)
MAX_VIOLATIONS_OUT = 20
USE_CASE = "flight.telemetry"  # the lock metrics' label of this use case


@dataclass(frozen=True)
class IngestResult:
    operation: OperationRecord
    received: int
    stored: int
    violations: list[Violation] = field(default_factory=list)


def monitor_settings(s: ConformanceSettings) -> MonitorSettings:
    """The monitor's tunables: the ``CONFORMANCE_*`` settings of the same names."""
    return MonitorSettings(**{f.name: getattr(s, f.name) for f in fields(MonitorSettings)})


# -------------------------------------------------------------------- validation


def validate(reports: list[PositionReport], settings: ConformanceSettings, now: float) -> None:
    """The batch's own sanity (422 naming every bad report): size, finite values, ranges, no far future."""
    if not reports:
        raise InvalidInput("invalid telemetry", ["reports: at least one report is needed"])
    if len(reports) > settings.max_batch:
        raise InvalidInput("invalid telemetry", [f"reports: at most {settings.max_batch} in one batch"])
    problems: list[str] = []
    seen: set[float] = set()
    for k, r in enumerate(reports):
        where = f"reports[{k}]"
        values = {"time": r.time, "lon": r.lon, "lat": r.lat, "altitude_m": r.altitude_m}
        for name in ("ground_speed_mps", "track_deg", "accuracy_h_m", "accuracy_v_m"):
            if getattr(r, name) is not None:
                values[name] = getattr(r, name)
        bad = [n for n, v in values.items() if not math.isfinite(v)]
        if bad:
            problems.append(f"{where}: not a finite number: {', '.join(bad)}")
            continue
        if not -180.0 <= r.lon <= 180.0 or not -90.0 <= r.lat <= 90.0:
            problems.append(f"{where}: lon must be in [-180, 180] and lat in [-90, 90]")
        if not -500.0 <= r.altitude_m <= 20_000.0:
            problems.append(f"{where}: altitude_m must be in [-500, 20000]")
        if r.time > now + settings.max_future_s:
            problems.append(f"{where}: time is {r.time - now:.1f} s in the future")
        if r.ground_speed_mps is not None and not 0.0 <= r.ground_speed_mps <= 200.0:
            problems.append(f"{where}: ground_speed_mps must be in [0, 200]")
        if r.track_deg is not None and not 0.0 <= r.track_deg <= 360.0:
            problems.append(f"{where}: track_deg must be in [0, 360]")
        for name in ("accuracy_h_m", "accuracy_v_m"):
            v = getattr(r, name)
            if v is not None and not 0.0 <= v <= 1000.0:
                problems.append(f"{where}: {name} must be in [0, 1000]")
        if r.time in seen:
            problems.append(f"{where}: two reports at the same time")
        seen.add(r.time)
    if problems:
        raise InvalidInput("invalid telemetry", problems[:50])


def _check_life(op: OperationRecord, reports: list[PositionReport], life: tuple[float, float]) -> None:
    t0, t1 = life
    problems = [
        f"reports[{k}]: time outside the operation's life ({t0:.0f} .. {t1:.0f} POSIX s)"
        for k, r in enumerate(reports)
        if not t0 <= r.time <= t1
    ]
    if problems:
        raise InvalidInput("telemetry outside the operation's life", problems[:50])


# -------------------------------------------------------------------- ingest


def _reports_local(frame: LocalFrame, reports: list[PositionReport]) -> Reports:
    lon = np.array([r.lon for r in reports])
    lat = np.array([r.lat for r in reports])
    x, y = frame.to_local(lon, lat)

    def col(name: str) -> list[float]:
        return [np.nan if getattr(r, name) is None else float(getattr(r, name)) for r in reports]

    return Reports.of(
        [r.time for r in reports],
        np.atleast_1d(x),
        np.atleast_1d(y),
        [r.altitude_m for r in reports],
        col("accuracy_h_m"),
        col("accuracy_v_m"),
        col("ground_speed_mps"),
    )


def life_of(
    op: OperationRecord, promise: Promise, settings: ConformanceSettings, activated_at: float | None
) -> tuple[float, float]:
    """The times a report may carry: from the activation window's opening to the contract's end + grace."""
    start = min(promise.time_start, (op.departure or promise.time_start)) - settings.activate_before_s
    if activated_at is not None:
        start = min(start, activated_at)
    return start, promise.time_end + settings.end_grace_s


def ingest(
    ctx: ServiceContext, operation_id: UUID, owner: str | None, reports: list[PositionReport]
) -> IngestResult:
    """Store and check one batch (module docstring). ``owner`` None: no ownership check (auth off)."""
    settings = ctx.settings.conformance
    try:
        validate(reports, settings, time.time())
        result = _ingest(ctx, operation_id, owner, reports, locked=False)
        if result is None:  # the batch changes the state: again under the airspace lock
            result = _ingest(ctx, operation_id, owner, reports, locked=True)
    except ServiceError as exc:  # refused whole: counted by the error's kind (a bounded set)
        ctx.metrics.telemetry_refused(len(reports), type(exc).__name__)
        raise
    assert result is not None
    ctx.metrics.telemetry_ingested(len(reports))
    return result


@contextlib.contextmanager
def _unit_of_work(ctx: ServiceContext, locked: bool) -> Iterator[UnitOfWork]:
    """A unit of work; ``locked``: it takes the airspace lock first (then the row), like every writer,
    and tells the metrics the lock's wait and its hold until the commit or roll-back, in seconds. The
    planner's in-memory view is not touched here: it picks the change up by its sequence number at its
    next sync."""
    held_from: float | None = None
    try:
        with ctx.uow() as uow:
            if locked:
                t0 = time.perf_counter()
                uow.lock()
                held_from = time.perf_counter()
                ctx.metrics.lock_waited(USE_CASE, held_from - t0)
            yield uow
    finally:
        if held_from is not None:
            ctx.metrics.lock_held(USE_CASE, time.perf_counter() - held_from)


def _ingest(
    ctx: ServiceContext, operation_id: UUID, owner: str | None, reports: list[PositionReport], locked: bool
) -> IngestResult | None:
    settings = ctx.settings.conformance
    mon = monitor_settings(settings)
    with _unit_of_work(ctx, locked) as uow:
        locked_op = uow.telemetry.lock_operation(operation_id)
        if locked_op is None:
            raise NotFound(f"operation {operation_id} not found")
        op, status = locked_op
        if owner is not None and op.owner != owner:
            raise NotManager(f"operation {operation_id} belongs to another operator")
        if op.state not in IN_FLIGHT:
            raise Conflict(
                f"operation {operation_id} is {op.state.value}: telemetry needs an activated operation"
            )
        promise = PROMISES.get(uow, op, ctx)
        _check_life(op, reports, life_of(op, promise, settings, status.activated_at))
        local = _reports_local(promise.frame, reports)
        last = status.last_report_at
        # the gap check starts from the newest stored report, or from the activation (or, on the
        # pad, from the departure: check_reports)
        start = last if last is not None else status.activated_at
        previous = start if start is not None and start < local.t[0] else None
        check = check_reports(
            local,
            promise.volumes,
            promise.schedule,
            promise.model,
            mon,
            previous_time=previous if op.state is OperationState.ACTIVATED else None,
        )
        state = FlightState(op.state.value)
        since = status.nonconforming_since
        # only reports newer than the newest stored one drive the state (a late retry does not)
        fresh = np.ones(len(local), dtype=bool) if last is None else local.t > last
        idx = np.flatnonzero(fresh)
        if len(idx):
            sub = Check(tuple(check.violations[i] for i in idx))
            transitions = run_batch(state, since, sub, local.t[idx], mon.contingent_after_s)
        else:
            transitions = []
        final = transitions[-1] if transitions else None
        new_state = final.state if final else state
        refresh = (
            len(idx) > 0
            and new_state is not FlightState.ACTIVATED
            and off_nominal.off_nominal_due(uow, op, local)
        )
        if (final is not None or refresh) and not locked:
            return None  # roll back (nothing written), re-run under the airspace lock
        by_time = sorted(reports, key=lambda r: r.time)  # the order of ``local`` and ``check``
        stored = uow.telemetry.add_batch(op.id, by_time, check.conforming)
        violations = [v for i in idx for v in check.violations[i]]
        if final is not None or refresh:
            if new_state.value != op.state.value:
                ctx.metrics.conformance_transition(op.state.value, new_state.value)
            op = off_nominal.flight_state_change(
                uow,
                op,
                new_state,
                reason=reason_for(final, violations, mon.contingent_after_s),
                violations=violations,
                last=_last_report(local),
                settings=mon,
                uss=ctx.settings.uss,
                nonconforming_since=final.nonconforming_since if final else since,
            )
        return IngestResult(op, len(reports), stored, violations[:MAX_VIOLATIONS_OUT])


def _last_report(local: Reports) -> dict[str, float]:
    i = len(local) - 1
    gs = local.ground_speed_mps[i]
    return {
        "t": float(local.t[i]),
        "x": float(local.x[i]),
        "y": float(local.y[i]),
        "alt": float(local.alt[i]),
        "gs": float(gs) if math.isfinite(gs) else math.nan,
        "acc_h": float(np.nan_to_num(local.accuracy_h_m[i], nan=0.0)),
        "acc_v": float(np.nan_to_num(local.accuracy_v_m[i], nan=0.0)),
    }


def telemetry_after(
    ctx: ServiceContext, operation_id: UUID, owner: str | None, after: float | None, limit: int = 1000
) -> tuple[OperationRecord, list[TelemetryRecord]]:
    """Stored reports of one operation after ``after`` (POSIX s), oldest first."""
    with ctx.uow() as uow:
        op = uow.operations.get(operation_id)
        if op is None:
            raise NotFound(f"operation {operation_id} not found")
        if owner is not None and op.owner != owner:
            raise NotManager(f"operation {operation_id} belongs to another operator")
        return op, uow.telemetry.after(operation_id, after, limit)


def latest_positions(
    ctx: ServiceContext, limit: int = 2000
) -> list[tuple[OperationRecord, TelemetryRecord | None, str | None]]:
    """Operations in flight with their newest report and why they are off-nominal (the map's live layer)."""
    with ctx.uow() as uow:
        ops = [o for s in IN_FLIGHT for o in uow.operations.page(state=s, limit=limit)]
        latest = uow.telemetry.latest_of([o.id for o in ops])
        why = {o.id: (uow.flight.get(o.id) or FlightStatus()).conformance_reason for o in ops}
    return [(o, latest.get(o.id), why[o.id]) for o in ops]
