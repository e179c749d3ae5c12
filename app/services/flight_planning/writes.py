"""Writes of the flight_planning use cases: a flight plan's operation created, modified, ended.

Call these holding the airspace lock (``ctx.locked()``). The operation's contract is the driver's
volumes (kind ``contract``); an off-nominal state adds them as ``off_nominal`` volumes instead, keeping
the last nominal volumes while Nonconforming and none while Contingent (F3548). State changes and the
OVN go through :mod:`app.services.operations.lifecycle`; subscribers are notified in the same transaction.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from uuid import UUID

from app.domain import f3548_rules as rules
from app.domain.airspace import Airspace
from app.domain.volume4d import Volume4D
from app.services.context import ServiceContext
from app.services.errors import NotManager, ServiceError
from app.services.flight_planning.checks import airspace_hits, as_volume4d, volume_records
from app.services.operations import lifecycle
from app.services.operations.events import record_event
from app.services.ports import UnitOfWork
from app.services.records.flight_planning import FlightPlanRecord
from app.services.records.operations import OperationRecord, OperationState, VolumeKind
from app.services.uss import publishing

SOURCE = "flight_planning"  # intent["source"] of operations made through the interface
CLOSED_REASON = "closed through the flight_planning interface"


class NotPlanOwner(NotManager):
    """Another user's flight plan (the API answers 403)."""


def f3548_state(op: OperationRecord | None) -> str | None:
    """The F3548 state of a published operation, None when it has none (never planned, or ended)."""
    if op is None:
        return None
    return op.state.value if op.state.value in rules.SHARED_STATES else None


def operation_of(uow: UnitOfWork, plan: FlightPlanRecord | None) -> OperationRecord | None:
    """The live operation of a flight plan (locked for update), None when it has none."""
    if plan is None or plan.operation_id is None:
        return None
    op = uow.operations.get(plan.operation_id, for_update=True)
    return op if f3548_state(op) is not None else None


def nominal_volumes(uow: UnitOfWork, op: OperationRecord | None) -> list[Volume4D]:
    """The operation's current nominal (contract) volumes, for the pre-existing-conflict test."""
    if op is None:
        return []
    return [as_volume4d(v) for v in uow.volumes.of(op.id, VolumeKind.CONTRACT)]


def airspace_conflicts(ctx: ServiceContext, volumes: Sequence[Volume4D]) -> list[str]:
    """NFZs and active constraints the volumes meet (none when no airspace is loaded)."""
    try:
        airspace: Airspace | None = ctx.view.airspace
    except (AssertionError, ServiceError):
        airspace = None
    return airspace_hits(airspace, volumes)


def write(
    uow: UnitOfWork,
    ctx: ServiceContext,
    owner: str,
    op: OperationRecord | None,
    op_id: UUID,
    target: str,
    priority: int,
    nominal: Sequence[Volume4D],
    off_nominal: Sequence[Volume4D],
    flight_plan_id: UUID,
) -> OperationRecord:
    """Create or modify the flight plan's operation in state ``target`` with these volumes.

    Off-nominal (``off_nominal`` given): the operation keeps its contract and publishes the area as
    its off-nominal volumes (:func:`app.services.operations.lifecycle.publish_flight_state`). Otherwise
    the area
    becomes the contract; a new operation is created, or the existing one modified in place.
    """
    state = OperationState(target)
    if off_nominal:
        assert op is not None, "an off-nominal state needs an existing intent (F3548 transitions)"
        records = volume_records(op_id, off_nominal, VolumeKind.OFF_NOMINAL, first_ordinal=1000)
        reason = f"reported {target} through the flight_planning interface"
        return lifecycle.publish_flight_state(uow, op, state, ctx.settings.uss, reason, off_nominal=records)
    seq = uow.next_seq()
    records = volume_records(op_id, nominal, VolumeKind.CONTRACT)
    t0 = min(v.time_start for v in nominal)
    t1 = max(v.time_end for v in nominal)
    lo = min(v.altitude_lower for v in nominal)
    hi = max(v.altitude_upper for v in nominal)
    now = time.time()
    if op is None:
        first = nominal[0].polygon_wgs84().centroid
        last = nominal[-1].polygon_wgs84().centroid
        rec = OperationRecord(
            id=op_id,
            owner=owner,
            state=state,
            ovn=lifecycle.new_ovn(),
            version=1,
            priority=priority,
            intent={"source": SOURCE, "flight_plan_id": str(flight_plan_id)},
            origin_ref=None,
            destination_ref=None,
            origin_lonlat=(float(first.x), float(first.y)),
            destination_lonlat=(float(last.x), float(last.y)),
            earliest_departure=t0,
            latest_departure=t0,
            cruise_speed_mps=0.0,
            aircraft_type=SOURCE,
            altitude_lower_m=lo,
            altitude_upper_m=hi,
            monte_carlo={},
            route=None,
            departure=t0,
            arrival=t1,
            created_at=now,
            updated_at=now,
            deadline_at=now,
            seq=seq,
            job_progress=100,
            decided_at=now,
        )
        uow.operations.add(rec)
    else:
        rec = replace(
            op,
            state=state,
            ovn=lifecycle.new_ovn(),
            version=op.version + 1,
            priority=priority,
            earliest_departure=t0,
            latest_departure=t0,
            departure=t0,
            arrival=t1,
            altitude_lower_m=lo,
            altitude_upper_m=hi,
            updated_at=now,
            seq=seq,
        )
        uow.operations.save(rec)
    uow.volumes.replace(op_id, records, seq)  # the contract; off-nominal volumes (if any) go
    publishing.on_operation_published(uow, rec, records, ctx.settings.uss)
    if op is not None and op.state is not state:
        record_event(uow, rec, "state", {"from": op.state.value, "to": state.value, "reason": SOURCE})
    return rec


def close(uow: UnitOfWork, ctx: ServiceContext, op: OperationRecord) -> OperationRecord:
    """End the operation: its volumes are freed and subscribers told (OPIN0040: no longer shared)."""
    return lifecycle.end_operation(uow, op, OperationState.ENDED, CLOSED_REASON)


def clear(uow: UnitOfWork, ctx: ServiceContext, extent: Volume4D) -> list[str]:
    """End every live operation of ours meeting ``extent``; returns their ids."""
    ended = []
    for op_id in publishing.operations_near(uow, extent, list(VolumeKind)):
        op = uow.operations.get(op_id, for_update=True)
        if op is None or op.state.value not in (*rules.SHARED_STATES, "Planned"):
            continue
        state = OperationState.ENDED if f3548_state(op) is not None else OperationState.CANCELLED
        lifecycle.end_operation(uow, op, state, "cleared by the test director (clear_area_requests)")
        ended.append(str(op_id))
    for plan in uow.flight_plans.with_operations([UUID(i) for i in ended]):
        uow.flight_plans.delete(plan.id)
    return ended
