"""Use case: an operator changes its own Planned or Accepted (not yet departed) operation.

``PUT /operations/{id}`` with the current OVN and a changed intent (departure window, cruise speed,
altitude band, priority). In one transaction under the airspace lock, with the operation's row locked
(so concurrent modifications of one operation serialise): the OVN is checked (stale: 409), the new
intent validated (422), re-planned against the current occupancy ignoring the operation's own volumes
(no route: 409 saying why, and nothing changes: the old contract stays in force), and stored as the
next route version with its reservation corridor beside the old contract, which stays valid and
published until the new one commits. An Accepted operation gets a contract job (same transaction); a
Planned one's own job, queued or running, picks the new route up (its route-version check). If the new
contract cannot be committed (conflicts after ``PLANNING_MAX_REPLANS``), the change is dropped: the old
intent, route and contract again, and an event for the operator (:func:`contract_commit.restore`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields, replace
from uuid import UUID

from app.domain.planning.route import NoRoute
from app.services.context import ServiceContext
from app.services.errors import Conflict, InvalidInput, NotFound
from app.services.operations.contract_commit import DEPARTURE_LEAD_S, snapshot, store_route
from app.services.operations.events import record_event
from app.services.operations.layers import op_bands
from app.services.operations.lifecycle import new_ovn
from app.services.operations.planning import PlanRequest, plan
from app.services.records.operations import (
    CONTRACT_TASK,
    JobStage,
    OperationRecord,
    OperationState,
    PendingReplan,
)


@dataclass(frozen=True)
class IntentChange:
    """The fields an operator may change (None: unchanged). Times POSIX s, speed m/s, metres W84."""

    earliest_departure: float | None = None
    latest_departure: float | None = None
    cruise_speed_mps: float | None = None
    altitude_lower_m: float | None = None
    altitude_upper_m: float | None = None
    priority: int | None = None

    def given(self) -> dict[str, float | int]:
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


def _problems(op: OperationRecord, new: dict[str, float], ctx: ServiceContext, now: float) -> list[str]:
    out = []
    if not new["latest_departure"] >= new["earliest_departure"]:
        out.append("latest_departure must not be before earliest_departure")
    if new["latest_departure"] < now + DEPARTURE_LEAD_S:
        out.append(f"latest_departure must be at least {DEPARTURE_LEAD_S:g} s from now")
    horizon = ctx.settings.limits.max_plan_horizon_days
    if new["latest_departure"] > now + horizon * 86400.0:
        out.append(f"latest_departure is more than {horizon:g} days ahead (the plan horizon)")
    if not 0.5 <= new["cruise_speed_mps"] <= 100.0:
        out.append("cruise_speed_mps must be between 0.5 and 100 m/s")
    if not new["altitude_lower_m"] < new["altitude_upper_m"]:
        out.append("altitude_lower_m must be below altitude_upper_m")
    return out


def modify_operation(
    ctx: ServiceContext, operation_id: UUID, owner: str | None, ovn: str, change: IntentChange
) -> OperationRecord:
    """Re-plan the operation for ``change`` (see the module docstring); returns the stored operation."""
    given = change.given()
    if not given:
        raise InvalidInput("invalid change", ["give at least one field to change"])
    now = time.time()
    with ctx.locked() as uow:
        op = uow.operations.get(operation_id, for_update=True)  # the row lock serialises modifications
        if op is None or (owner is not None and op.owner != owner):
            raise NotFound(f"operation {operation_id} not found")
        if ovn != op.ovn:
            raise Conflict(f"operation {operation_id}: OVN {ovn!r} is stale (it changed since)")
        if op.state not in (OperationState.PLANNED, OperationState.ACCEPTED):
            raise Conflict(
                f"operation {operation_id} is {op.state.value}: only a Planned or Accepted one can change"
            )
        if op.state is OperationState.ACCEPTED and op.departure is not None and op.departure <= now:
            raise Conflict(f"operation {operation_id} has departed: it can no longer change its intent")
        new = {
            "earliest_departure": op.earliest_departure,
            "latest_departure": op.latest_departure,
            "cruise_speed_mps": op.cruise_speed_mps,
            "altitude_lower_m": op.altitude_lower_m,
            "altitude_upper_m": op.altitude_upper_m,
            **{k: float(v) for k, v in given.items() if k != "priority"},
        }
        problems = _problems(op, new, ctx, now)
        if problems:
            raise InvalidInput("invalid change", problems)
        frame = ctx.view.base_airspace.frame
        req = PlanRequest(
            origin_xy=frame.point_to_local(*op.origin_lonlat),
            destination_xy=frame.point_to_local(*op.destination_lonlat),
            earliest_departure=max(new["earliest_departure"], now + DEPARTURE_LEAD_S),
            latest_departure=new["latest_departure"],
            cruise_speed_mps=new["cruise_speed_mps"],
            altitude_band=(new["altitude_lower_m"], new["altitude_upper_m"]),
            exclude=str(op.id),
            origin_ref=op.origin_ref,
            destination_ref=op.destination_ref,
            layers=op_bands(
                ctx,
                replace(
                    op,
                    intent={**op.intent, **given},
                    altitude_lower_m=new["altitude_lower_m"],
                    altitude_upper_m=new["altitude_upper_m"],
                ),
            ),
        )
        try:
            route = plan(ctx, req)
        except NoRoute as exc:
            ctx.view.invalidate()  # plan() took the operation out of the cached index; nothing was written
            kept = "contract" if op.state is OperationState.ACCEPTED else "route"
            raise Conflict(
                f"operation {operation_id}: the change cannot be planned ({exc.reason}); "
                f"the current {kept} stays in force"
            ) from None
        priority = int(given.get("priority", op.priority))
        intent = {**op.intent, **{k: v for k, v in given.items()}}
        accepted = op.state is OperationState.ACCEPTED
        previous = ((op.replan and op.replan.previous) or snapshot(op)) if accepted else None
        stored = store_route(
            uow,
            ctx,
            op,
            route,
            **new,
            priority=priority,
            intent=intent,
            replan=PendingReplan("modification", now, "the operator changed the intent", previous=previous),
            replans=0,
            ovn=new_ovn(),
            version=op.version + 1,
            deadline_at=max(op.deadline_at, now + ctx.settings.worker.contract_timeout_s),
            job_stage=JobStage.QUEUED if accepted else op.job_stage,
        )
        if accepted:
            job_id = uow.jobs.defer(
                CONTRACT_TASK,
                ctx.settings.worker.queue,
                {"operation_id": str(op.id)},
                lock=str(op.id),
                priority=priority,
            )
            uow.operations.set_job(op.id, job_id)
        record_event(
            uow,
            stored,
            "modified",
            {"changed": sorted(given), "route_version": stored.route_version, "ovn": stored.ovn},
        )
        return uow.operations.get(op.id) or stored
