"""Use cases of the InterUSS flight_planning v1 interface: the test driver plans our operations.

A flight plan's ``basic_information.area`` (Volume4Ds the driver gives; no Monte-Carlo) becomes one
operation whose contract is exactly those volumes. The F3548 state it asks for follows from
``usage_state`` and ``uas_state``: Planned -> Accepted, InUse -> Activated, Closed -> ended; a uas_state
of OffNominal or Contingent -> Nonconforming or Contingent, with the area as off-nominal volumes (the
last nominal volumes stay published beside them while Nonconforming). Before anything is written the
request passes the intent checks (OPIN0015-OPIN0040) and the F3548 decision table against our other
operations, foreign intents, the NFZs and the active constraints (:mod:`app.domain.f3548_rules`,
:mod:`app.services.flight_planning.checks`). ``execution_style``:

* ``Hypothetical``: the checks only; nothing is stored but the answer to the request_id;
* ``IfAllowed``: done when allowed, else ``Rejected`` (HTTP 200) and nothing changes;
* ``InReality``: the user already does it; an off-nominal report is always recorded, a nominal one
  that the table forbids is ``NotSupported`` (F3548 gives no way to publish it).

A modification keeps the operation's id and takes a new OVN and version. Every write holds the airspace
lock in one transaction, with the subscribers' notifications and the answer to the request_id (a
repeated request_id gets that first answer; reusing it for another request is a 409).
"""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass
from uuid import UUID

from app.domain import f3548_rules as rules
from app.domain.volume4d import f3548_time
from app.services.context import ServiceContext
from app.services.errors import Conflict, NoAirspace, NotFound
from app.services.flight_planning import writes as ops
from app.services.flight_planning.checks import (
    InvalidArea,
    NotSupportedArea,
    conflicts,
    parse_area,
    parse_extent,
)
from app.services.ports import JsonDict, UnitOfWork
from app.services.records.flight_planning import FlightPlanRecord, UserNotificationRecord
from app.services.records.operations import OperationRecord

API_NAME = "Flight Planning Automated Testing Interface"
API_VERSION = "v0.7.0"
STATUS_OF_STATE = {
    None: "NotPlanned",
    "Accepted": "Planned",
    "Activated": "OkToFly",
    "Nonconforming": "OffNominal",
    "Contingent": "OffNominal",
}


@dataclass(frozen=True)
class Outcome:
    result: str  # Completed, Rejected, Failed, NotSupported
    status: str  # the flight_plan_status after the request
    notes: str | None = None
    operation_id: UUID | None = None  # the plan's operation afterwards (None: none)


def status(ctx: ServiceContext) -> JsonDict:
    """``StatusResponse``: Ready when the database answers (a failure becomes a 503 problem)."""
    with ctx.uow() as uow:
        uow.state.peek()
    return {"status": "Ready", "api_name": API_NAME, "api_version": API_VERSION}


def _response(o: Outcome, as_planned: JsonDict | None) -> JsonDict:
    body: JsonDict = {
        "planning_result": o.result,
        "flight_plan_status": o.status,
        "includes_advisories": "NoAdvisoriesOrConditions",
    }
    if o.notes:
        body["notes"] = o.notes
    if as_planned is not None and o.result == "Completed":
        body["as_planned"] = as_planned
    return body


def _target(basic: JsonDict) -> str | None:
    usage = basic["usage_state"]
    if usage == "Closed":
        return None
    uas = basic.get("uas_state") or "Nominal"
    if uas == "OffNominal":
        return "Nonconforming"
    if uas == "Contingent":
        return "Contingent"
    return "Accepted" if usage == "Planned" else "Activated"


def upsert_flight_plan(ctx: ServiceContext, owner: str, flight_plan_id: UUID, request: JsonDict) -> JsonDict:
    """``UpsertFlightPlanResponse`` for a ``UpsertFlightPlanRequest`` dict (see the module docstring)."""
    request_id = str(request["request_id"])
    with ctx.uow() as uow:
        earlier = uow.planning_requests.get(request_id)
    if earlier is not None:
        return _repeat(earlier, "upsert", flight_plan_id)
    # as planned: what was asked, minus the telemetry, which this service does not inject
    plan: JsonDict = {k: v for k, v in request["flight_plan"].items() if k != "telemetry"}
    style = str(request["execution_style"])
    basic = plan["basic_information"]
    priority = int((plan.get("astm_f3548_21") or {}).get("priority") or 0)
    target = _target(basic)
    try:
        return _upsert_locked(ctx, owner, flight_plan_id, request_id, plan, style, priority, target)
    except NoAirspace as exc:  # a USS with no airspace loaded cannot check anything: Failed
        with ctx.uow() as uow:
            existing = uow.flight_plans.get(flight_plan_id)
        status = existing.flight_plan_status if existing is not None else "NotPlanned"
        return _response(Outcome("Failed", status, exc.detail), None)


def _upsert_locked(
    ctx: ServiceContext,
    owner: str,
    flight_plan_id: UUID,
    request_id: str,
    plan: JsonDict,
    style: str,
    priority: int,
    target: str | None,
) -> JsonDict:
    basic = plan["basic_information"]
    with ctx.locked() as uow:
        again = uow.planning_requests.get(request_id)
        if again is not None:
            return _repeat(again, "upsert", flight_plan_id)
        existing = uow.flight_plans.get(flight_plan_id, for_update=True)
        if existing is not None and not rules.may_change(existing.owner, owner):
            raise ops.NotPlanOwner(f"flight plan {flight_plan_id} belongs to another user")  # OPIN0035
        op = ops.operation_of(uow, existing)
        current = ops.f3548_state(op)
        if target is None:
            if op is not None and style != "Hypothetical":
                ops.close(uow, ctx, op)
            outcome = Outcome("Completed", "Closed")
        else:
            outcome = _plan(uow, ctx, owner, flight_plan_id, plan, style, priority, target, op, current)
        body = _response(outcome, plan)
        uow.planning_requests.add(request_id, "upsert", flight_plan_id, body)
        if style != "Hypothetical" and outcome.result == "Completed":
            uow.flight_plans.save(
                FlightPlanRecord(
                    id=flight_plan_id,
                    owner=owner,
                    operation_id=outcome.operation_id,
                    usage_state=basic["usage_state"],
                    uas_state=basic.get("uas_state") or "Nominal",
                    execution_style=style,
                    planning_result=outcome.result,
                    flight_plan_status=outcome.status,
                    priority=priority,
                    as_planned=plan,
                )
            )
    return body


def _repeat(earlier: tuple[str, UUID | None, JsonDict], kind: str, flight_plan_id: UUID | None) -> JsonDict:
    got_kind, got_id, response = earlier
    if got_kind != kind or got_id != flight_plan_id:
        raise Conflict("this request_id was already used for another request")
    return response


def _plan(
    uow: UnitOfWork,
    ctx: ServiceContext,
    owner: str,
    flight_plan_id: UUID,
    plan: JsonDict,
    style: str,
    priority: int,
    target: str,
    op: OperationRecord | None,
    current: str | None,
) -> Outcome:
    keep = None if op is None else op.id
    unchanged = STATUS_OF_STATE[current]
    try:
        area = parse_area(plan["basic_information"].get("area") or [])
    except NotSupportedArea as exc:
        return Outcome("NotSupported", unchanged, str(exc), keep)
    except InvalidArea as exc:
        return Outcome("Rejected", unchanged, str(exc), keep)
    off = target in rules.OFF_NOMINAL_STATES
    nominal, off_nominal = ([], area.volumes) if off else (area.volumes, [])
    now = time.time()
    problems = rules.intent_problems(target, current, nominal, off_nominal, now, vertices=area.vertices)
    if problems:
        return Outcome(
            "Rejected", unchanged, "; ".join(f"{p.requirement}: {p.reason}" for p in problems), keep
        )
    action = rules.action_for(current, target)
    new_status = STATUS_OF_STATE[target]
    if action is not rules.Action.OFF_NOMINAL:
        hits = ops.airspace_conflicts(ctx, area.volumes)
        if hits:
            note = f"the area meets no-fly zone(s) or constraint(s): {', '.join(hits[:5])}"
            return Outcome("NotSupported" if style == "InReality" else "Rejected", unchanged, note, keep)
    old = ops.nominal_volumes(uow, op)
    facts = conflicts(uow, area.volumes, old, None if op is None else op.id)
    blocked = rules.first_blocking(action, priority, facts, ctx.settings.uss.allow_same_priority_conflicts)
    if blocked is not None:
        d = blocked.decision
        note = f"{d.requirement}: {d.reason} ({blocked.other_id})"
        return Outcome("NotSupported" if style == "InReality" else "Rejected", unchanged, note, keep)
    if style == "Hypothetical":
        return Outcome("Completed", new_status, "hypothetical: nothing was changed", keep)
    op_id = op.id if op is not None else uuid.uuid4()
    ops.write(uow, ctx, owner, op, op_id, target, priority, nominal, off_nominal, flight_plan_id)
    if facts:
        n = len(facts)
        uow.user_notifications.add(
            owner,
            UserNotificationRecord(
                observed_at=time.time(),
                message=f"flight plan {flight_plan_id} is {target} in conflict with {n} other intent(s) "
                "(allowed by the F3548 priority rules)",
                conflicts="Single" if n == 1 else "Multiple",
                flight_plan_id=flight_plan_id,
            ),
        )
    return Outcome("Completed", new_status, None, op_id)


def delete_flight_plan(ctx: ServiceContext, flight_plan_id: UUID) -> JsonDict:
    """``DeleteFlightPlanResponse``: the plan's operation ends (its volumes are freed); 404 when unknown."""
    with ctx.locked() as uow:
        existing = uow.flight_plans.get(flight_plan_id, for_update=True)
        if existing is None:
            raise NotFound(f"flight plan {flight_plan_id} not found")
        op = ops.operation_of(uow, existing)
        if op is not None:
            ops.close(uow, ctx, op)
        uow.flight_plans.delete(flight_plan_id)
    return {
        "planning_result": "Completed",
        "flight_plan_status": "Closed",
        "includes_advisories": "NoAdvisoriesOrConditions",
    }


def clear_area(ctx: ServiceContext, request: JsonDict) -> JsonDict:
    """``ClearAreaResponse``: every operation of ours meeting the extent ends, and its flight plan goes."""
    request_id = str(request["request_id"])
    with ctx.uow() as uow:
        earlier = uow.planning_requests.get(request_id)
    if earlier is not None:
        return _repeat(earlier, "clear_area", None)
    try:
        extent = parse_extent(request["extent"])
    except InvalidArea as exc:
        body = {"outcome": {"success": False, "message": str(exc)}}
        return body
    try:
        with ctx.locked() as uow:
            ended = ops.clear(uow, ctx, extent)
            body = {
                "outcome": {
                    "success": True,
                    "message": f"{len(ended)} operation(s) ended",
                    "details": {"ended_operations": ended},
                }
            }
            uow.planning_requests.add(request_id, "clear_area", None, body)
    except NoAirspace:
        return {"outcome": {"success": True, "message": "no airspace is loaded, so no flight of ours exists"}}
    return body


def user_notifications(ctx: ServiceContext, owner: str, after: float, before: float | None) -> JsonDict:
    """``QueryUserNotificationsResponse``: what this user was shown in [after, before or now]."""
    t1 = time.time() if before is None else before
    with ctx.uow() as uow:
        recs = uow.user_notifications.between(owner, after, t1)
    return {
        "user_notifications": [
            {
                "observed_at": f3548_time(r.observed_at),
                "message": r.message,
                "conflicts": r.conflicts,
            }
            for r in recs
        ]
    }
