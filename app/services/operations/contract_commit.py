"""The contract job's steps under the airspace lock: prove a contract, store a new route, fail or accept.

Who the job decides: a Planned operation, or an Accepted one with a pending re-plan (``replan``
set: a constraint or airspace change met its contract, or its operator changed the intent); the
Accepted one keeps its old contract, published and reserved, until the new one commits.

Route versions: every stored route gets the next ``route_version``; the job simulates one version and
the commit proves the contract against that version's stored reservation corridor
(:func:`app.domain.contracts.check.check_contract`), so a job that an airspace change, a modification or
a retried twin overtook never accepts the contract of a replaced route.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, replace
from typing import Any, TypeGuard

from app.domain.airspace import NoFlyZone
from app.domain.contracts.check import CommitFacts, Violation, ViolationKind, check_contract
from app.domain.occupancy import Obstacle4D
from app.domain.planning.route import NoRoute, Route
from app.domain.volumes import Contract
from app.services.context import ServiceContext
from app.services.conversions import contract_records, obstacles, route_record
from app.services.operations import pad_slots
from app.services.operations.events import record_event
from app.services.operations.layers import op_bands
from app.services.operations.lifecycle import accept_operation, end_operation, new_ovn
from app.services.operations.planning import PlanRequest, plan, reserve
from app.services.ports import UnitOfWork
from app.services.records.operations import (
    JobStage,
    OperationRecord,
    OperationState,
    RouteRecord,
    VolumeKind,
    VolumeRecord,
)
from app.services.records.pads import SlotKind

REPLAN_CAUSES = ("constraint", "airspace", "modification")
DEPARTURE_LEAD_S = 30.0  # a re-planned route departs at least this long after the re-plan


def pending(op: OperationRecord | None) -> TypeGuard[OperationRecord]:
    """True when the contract job has a decision to make for ``op``."""
    return op is not None and op.contract_pending


def corridor(uow: UnitOfWork, ctx: ServiceContext, op: OperationRecord) -> list[Obstacle4D]:
    """The operation's stored reservation corridor (local metres): what the planner kept clear."""
    records = uow.volumes.of(op.id, VolumeKind.RESERVATION)
    return obstacles(str(op.id), records, ctx.view.base_airspace.frame)


def prove(
    uow: UnitOfWork, ctx: ServiceContext, op: OperationRecord, contract: Contract, simulated_version: int
) -> list[Violation]:
    """Every violation of ``contract`` (empty: proven): NFZs and active constraints, the corridor, the
    intent's altitude band and the route version (``op`` read under the lock), and its pad slots."""
    return proof(uow, ctx, op, contract, simulated_version) + pad_violations(uow, ctx, op)


def proof(
    uow: UnitOfWork,
    ctx: ServiceContext,
    op: OperationRecord,
    contract: Contract,
    simulated_version: int,
    zones: Sequence[NoFlyZone] | None = None,
    corridor_obstacles: list[Obstacle4D] | None = None,
) -> list[Violation]:
    """:func:`prove` without the pad slots: pure given the route version's corridor
    (``corridor_obstacles``, read when not given) and the ``zones`` (the view's NFZs and constraints
    when not given), so the contract job may run it before the lock and, under the lock, only check
    that the route version and the zones are still the ones it was run against."""
    facts = CommitFacts(
        corridor=corridor(uow, ctx, op) if corridor_obstacles is None else corridor_obstacles,
        zones=list(ctx.view.airspace.nfzs) if zones is None else list(zones),
        intent_band=(op.altitude_lower_m, op.altitude_upper_m),
        simulated_version=simulated_version,
        stored_version=op.route_version,
        footprint_margin_m=ctx.settings.planning.footprint_margin_m,
    )
    return check_contract(contract, facts)


def pad_violations(uow: UnitOfWork, ctx: ServiceContext, op: OperationRecord) -> list[Violation]:
    """The operation's pad slots as the database holds them (call under the lock)."""
    return [
        Violation(ViolationKind.PAD, None, f"pad slot: {why}")
        for why in pad_slots.commit_problems(uow, ctx, op)
    ]


def store_route(
    uow: UnitOfWork, ctx: ServiceContext, op: OperationRecord, route: Route, **changes: Any
) -> OperationRecord:
    """Store ``route`` as the operation's next route version with its reservation corridor; an Accepted
    operation keeps its contract volumes beside it (valid until the new contract commits)."""
    seq = uow.next_seq()
    band = (op.altitude_lower_m, op.altitude_upper_m)
    if "altitude_lower_m" in changes or "altitude_upper_m" in changes:
        band = (changes.get("altitude_lower_m", band[0]), changes.get("altitude_upper_m", band[1]))
    changed = {k: changes[k] for k in ("intent", "altitude_lower_m", "altitude_upper_m") if k in changes}
    volumes = reserve(ctx, op.id, route, band, op_bands(ctx, replace(op, **changed)))
    if op.state is OperationState.ACCEPTED:
        volumes = uow.volumes.of(op.id, VolumeKind.CONTRACT) + volumes
    uow.volumes.replace(op.id, volumes, seq)
    pad_slots.book(uow, ctx, op.id, route, op.origin_ref, op.destination_ref, seq)  # raises NoRoute
    stored = replace(
        op,
        route=route_record(route, ctx.view.base_airspace.frame),
        departure=float(route.departure),
        arrival=float(route.arrival),
        route_version=op.route_version + 1,
        route_stale=False,
        updated_at=time.time(),
        seq=seq,
        **changes,
    )
    uow.operations.save(stored)
    return stored


def replan_request(op: OperationRecord, ctx: ServiceContext, now: float | None = None) -> PlanRequest:
    """The operation's flight in its own departure window (never earlier than now + a lead), ignoring
    its own volumes."""
    frame = ctx.view.base_airspace.frame
    now = time.time() if now is None else now
    return PlanRequest(
        origin_xy=frame.point_to_local(*op.origin_lonlat),
        destination_xy=frame.point_to_local(*op.destination_lonlat),
        earliest_departure=max(op.earliest_departure, now + DEPARTURE_LEAD_S),
        latest_departure=op.latest_departure,
        cruise_speed_mps=op.cruise_speed_mps,
        altitude_band=(op.altitude_lower_m, op.altitude_upper_m),
        exclude=str(op.id),
        origin_ref=op.origin_ref,
        destination_ref=op.destination_ref,
        layers=op_bands(ctx, op),
    )


def replan_route(ctx: ServiceContext, op: OperationRecord) -> tuple[PlanRequest, Route]:
    """A new route for ``op`` in its departure window against the view as it is (raises NoRoute)."""
    req = replan_request(op, ctx)
    if req.earliest_departure > req.latest_departure:
        raise NoRoute("its departure window has passed")
    return req, plan(ctx, req)


def store_replan(
    uow: UnitOfWork, ctx: ServiceContext, op: OperationRecord, route: Route, counted: bool
) -> OperationRecord:
    """Store a re-planned route (under the lock); ``counted`` re-plans (after a failed commit) count
    towards ``PLANNING_MAX_REPLANS``."""
    return store_route(
        uow,
        ctx,
        op,
        route,
        replans=op.replans + (1 if counted else 0),
        ovn=new_ovn(),
        version=op.version + 1,
        job_stage=JobStage.REPLANNED,
    )


def replan(uow: UnitOfWork, ctx: ServiceContext, op: OperationRecord, counted: bool) -> OperationRecord:
    """A new route in the departure window against the current occupancy, stored (under the lock;
    raises NoRoute)."""
    return store_replan(uow, ctx, op, replan_route(ctx, op)[1], counted)


def because(op: OperationRecord) -> str:
    """Why the operation is being re-planned, with the constraint's id when there is one."""
    pending = op.replan
    if pending is None or pending.cause == "modification":
        return ""
    cid = f" {pending.constraint_id}" if pending.constraint_id is not None else ""
    what = {"constraint": f"constraint{cid}", "airspace": "a new airspace version"}
    text = pending.reason or what.get(pending.cause, pending.cause)
    return f" (re-planned because of {text})"


def fail(uow: UnitOfWork, ctx: ServiceContext, op: OperationRecord, reason: str) -> OperationState:
    """The operation cannot get a contract: a Planned one, or an Accepted one whose contract a change
    invalidated, is Rejected with the reason (and the constraint's id); an Accepted one whose operator
    asked for a change keeps its old intent, route and contract (the change is dropped)."""
    pending = op.replan
    if (
        op.state is OperationState.ACCEPTED
        and pending
        and pending.cause == "modification"
        and pending.previous
    ):
        restore(uow, ctx, op, reason)
        return OperationState.ACCEPTED
    end_operation(uow, op, OperationState.REJECTED, reason + because(op))
    return OperationState.REJECTED


PREVIOUS_FIELDS = (
    "intent",
    "priority",
    "earliest_departure",
    "latest_departure",
    "cruise_speed_mps",
    "altitude_lower_m",
    "altitude_upper_m",
    "departure",
    "arrival",
)


def snapshot(op: OperationRecord) -> dict[str, Any]:
    """What a modification may change, to restore it if the change cannot be contracted."""
    out: dict[str, Any] = {k: getattr(op, k) for k in PREVIOUS_FIELDS}
    out["route"] = None if op.route is None else asdict(op.route)
    out["route_version"] = op.route_version
    return out


def restore(uow: UnitOfWork, ctx: ServiceContext, op: OperationRecord, reason: str) -> OperationRecord:
    """Drop a pending modification: the old intent and route again, the reservation freed, the old
    contract (never removed) in force; the operator gets an event."""
    prev = dict(op.replan.previous or {}) if op.replan is not None else {}
    seq = uow.next_seq()
    uow.volumes.replace(op.id, uow.volumes.of(op.id, VolumeKind.CONTRACT), seq)
    uow.pads.replace(op.id, [], SlotKind.RESERVATION, seq)  # the old contract's slots stay
    route = prev.pop("route", None)
    prev.pop("route_version", None)
    version = op.route_version + 1
    restored = replace(
        op,
        **{k: v for k, v in prev.items() if k in PREVIOUS_FIELDS},
        route=None if route is None else RouteRecord(**route),
        route_version=version,
        contract_route_version=version,
        route_stale=False,
        replan=None,  # decided: the old contract restored
        ovn=new_ovn(),
        version=op.version + 1,
        job_stage=JobStage.DONE,
        job_progress=100,
        updated_at=time.time(),
        seq=seq,
    )
    uow.operations.save(restored)
    record_event(uow, restored, "modification_rejected", {"reason": reason})
    uow.notify_decided(str(op.id))
    return restored


def accept(
    uow: UnitOfWork,
    ctx: ServiceContext,
    op: OperationRecord,
    contract: Contract,
    version: int,
    records: list[VolumeRecord] | None = None,
    prepared: object | None = None,
) -> OperationRecord:
    """Accepted with ``contract`` (of route ``version``; ``records``: its volume records, converted before
    the lock when given; ``prepared``: their rows, from ``uow.volumes.prepare``): they replace every
    volume of the operation (the reservation and, after a re-plan, the old contract); a re-planned one
    tells its operator."""
    pending = op.replan
    cleared = replace(op, contract_route_version=version, route_stale=False, replan=None)  # decided
    seq = uow.next_seq()
    if records is None:
        records = contract_records(op.id, contract, ctx.view.base_airspace.frame)
    fm = None if contract.flight_model is None else contract.flight_model.to_json()  # its promise (issue 12)
    uow.pads.promote(op.id, seq)  # the committed route's pad slots become the contract's
    accepted = accept_operation(
        uow, cleared, records, seq, ctx.settings.uss, flight_model=fm, prepared=prepared
    )
    if pending is not None:
        payload = {"cause": pending.cause, "route_version": version, "ovn": accepted.ovn}
        if pending.constraint_id is not None:
            payload["constraint_id"] = str(pending.constraint_id)
        record_event(uow, accepted, "replanned", payload)
    return accepted
