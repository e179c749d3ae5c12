"""Use case: plan an intent under the airspace lock, store it with its reservation, enqueue its contract."""

from __future__ import annotations

import logging
import time
import uuid
from dataclasses import asdict, dataclass, replace
from typing import Any

from app.domain.pads import PadSlot
from app.domain.planning.route import NoRoute, Route
from app.observability.context import bind_operation
from app.services.context import ServiceContext
from app.services.conversions import route_record
from app.services.operations import pad_slots
from app.services.operations.intent_resolution import Flight, resolve
from app.services.operations.lifecycle import new_ovn
from app.services.operations.planning import PlanRequest, plan, reserve, still_clear
from app.services.ports import UnitOfWork
from app.services.records.operations import (
    CONTRACT_TASK,
    Intent,
    JobStage,
    OperationRecord,
    OperationState,
    VolumeRecord,
)

log = logging.getLogger(__name__)


def _search(ctx: ServiceContext, req: PlanRequest) -> Route | NoRoute:
    """The planned route, or the NoRoute saying why there is none. Logs the planning time (INFO
    ``plan_ms=``, read by ``benchmarks/metro_day.py``)."""
    t0 = time.perf_counter()
    try:
        found: Route | NoRoute = plan(ctx, req)
    except NoRoute as exc:
        found = exc
    log.info(
        "plan_ms=%.1f live=%d %s",
        1000.0 * (time.perf_counter() - t0),
        len(ctx.view.index.owners()),
        "planned" if isinstance(found, Route) else "no route",
    )
    return found


def submit_operation(ctx: ServiceContext, intent: Intent) -> OperationRecord:
    """Plan and store one intent. Returns the stored operation (Planned, or Rejected when no route).

    With ``PLANNING_SUBMIT_SEARCH_TRIES`` > 0 the search runs without the airspace lock (holding this
    process's view, synced to the last committed sequence S), so that the contract workers' commits
    and other writers are not held up by it; the lock is taken for the final check and the store only,
    as the contract job's re-plans do. Under the lock, on the same airspace version:

    * a route is stored only if it passes the planner's own check against everything committed since S
      (:func:`app.services.operations.planning.still_clear`); if something met it, the search is tried
      again, and after the last try it runs under the lock;
    * no route: the intent is rejected, the serial outcome of planning it at S.

    0 tries: the search runs under the lock (measured in ``benchmarks/concurrency.py --search-tries``;
    README, "Who holds the airspace lock").
    """
    now = time.time()
    rec: OperationRecord | None = None
    with ctx.view.mutex:  # one search at a time in this process, and the view stays as it was searched
        for _ in range(ctx.settings.planning.submit_search_tries):
            ctx.presync()
            version = ctx.view.airspace_version
            if version is None:  # no airspace yet: the locked path says so (409)
                break
            flight = resolve(ctx, intent)
            try:
                found = _search(ctx, flight.request)
            except BaseException:
                ctx.view.invalidate()
                raise
            ctx.presync()  # what committed meanwhile, and the planner for it, before the lock
            ctx.view.planner()
            corridor = _Corridor.of(ctx, flight, found, rows=True)  # before the lock, for this version
            stored: _Stored | None = None
            with ctx.locked() as uow:
                if ctx.view.airspace_version == version and (
                    isinstance(found, NoRoute) or still_clear(ctx, flight.request, found)
                ):
                    stored = _store(uow, ctx, intent, flight, found, now, corridor)
            if stored is not None:  # committed
                rec = stored.applied_to(ctx)
                break
            log.info("a commit met the new intent's route; planning again")
        if rec is None:
            with ctx.locked() as uow:
                flight = resolve(ctx, intent)
                stored = _store(uow, ctx, intent, flight, _search(ctx, flight.request), now)
            rec = stored.applied_to(ctx)
    bind_operation(rec.id)  # the rest of this request's log lines name it
    log.info("operation %s %s (contract job %s)", rec.id, rec.state.value, rec.job_id)
    return rec


@dataclass(frozen=True)
class _Corridor:
    """The new operation's id and its route's reservation records, computed without the lock: they
    depend only on the route, the planner's parameters and the frame of the airspace version searched
    (the store checks that version under the lock)."""

    op_id: uuid.UUID
    volumes: list[VolumeRecord]
    prepared: object | None = None  # their rows (uow.volumes.prepare), when built before the lock

    @classmethod
    def of(cls, ctx: ServiceContext, flight: Flight, found: Route | NoRoute, rows: bool = False) -> _Corridor:
        op_id = uuid.uuid4()
        if isinstance(found, NoRoute):
            return cls(op_id, [])
        req = flight.request
        volumes = reserve(ctx, op_id, found, req.altitude_band, req.layers)
        if not rows:
            return cls(op_id, volumes)
        with ctx.uow() as uow:  # (converting needs no statement)
            return cls(op_id, volumes, uow.volumes.prepare(volumes))


@dataclass(frozen=True)
class _Stored:
    """What :func:`_store` wrote in change ``seq``: the operation, its reservation volumes and pad slots."""

    rec: OperationRecord
    seq: int
    volumes: list[VolumeRecord]
    slots: list[PadSlot]

    def applied_to(self, ctx: ServiceContext) -> OperationRecord:
        """Once committed: the write put in this process's view (:meth:`AirspaceView.apply_own`), so its
        next sync does not read it back; returns the operation."""
        ctx.view.apply_own(self.seq, self.rec.id, self.volumes, self.slots)
        return self.rec


def _store(
    uow: UnitOfWork,
    ctx: ServiceContext,
    intent: Intent,
    flight: Flight,
    found: Route | NoRoute,
    now: float,
    corridor: _Corridor | None = None,
) -> _Stored:
    """Store the operation (Planned with its corridor and queued contract job, or Rejected);
    ``corridor``: its id and reservation as built before the lock (None: built here)."""
    route = found if isinstance(found, Route) else None
    airspace = ctx.view.base_airspace
    band = flight.request.altitude_band
    corridor = corridor or _Corridor.of(ctx, flight, found)
    op_id = corridor.op_id
    seq = uow.next_seq()
    rec = OperationRecord(
        id=op_id,
        owner=intent.owner,
        state=OperationState.PLANNED if route is not None else OperationState.REJECTED,
        ovn=new_ovn(),
        version=1,
        priority=intent.priority,
        intent=_intent_json(intent),
        origin_ref=flight.origin[0],
        destination_ref=flight.destination[0],
        origin_lonlat=flight.origin[2],
        destination_lonlat=flight.destination[2],
        earliest_departure=intent.earliest_departure,
        latest_departure=intent.latest_departure,
        cruise_speed_mps=intent.cruise_speed_mps,
        aircraft_type=flight.aircraft_type,
        altitude_lower_m=band[0],
        altitude_upper_m=band[1],
        monte_carlo={**flight.monte_carlo, "aircraft_type": flight.aircraft_type},
        route=None if route is None else route_record(route, airspace.frame),
        departure=None if route is None else float(route.departure),
        arrival=None if route is None else float(route.arrival),
        created_at=now,
        updated_at=now,
        deadline_at=now + ctx.settings.worker.contract_timeout_s,
        seq=seq,
        rejection_reason=f"no route: {found.reason}" if isinstance(found, NoRoute) else None,
        decided_at=None if route is not None else now,
    )
    uow.operations.add(rec)
    if route is None:
        return _Stored(rec, seq, [], [])
    volumes = corridor.volumes
    uow.volumes.replace(op_id, volumes, seq, corridor.prepared)
    slots = pad_slots.book(uow, ctx, op_id, route, flight.origin[0], flight.destination[0], seq)
    job_id = uow.jobs.defer(
        CONTRACT_TASK,
        ctx.settings.worker.queue,
        {"operation_id": str(op_id)},
        lock=str(op_id),
        priority=intent.priority,
    )
    uow.operations.set_job(op_id, job_id)
    return _Stored(replace(rec, job_id=job_id, job_stage=JobStage.QUEUED), seq, volumes, slots)


def _intent_json(intent: Intent) -> dict[str, Any]:
    d = asdict(intent)
    return {k: v for k, v in d.items() if v is not None}
