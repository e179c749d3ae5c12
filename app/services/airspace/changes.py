"""Airspace changes propagate to the operations they meet (called in the change's own transaction).

When a constraint is created, changed or deleted, or a new airspace version is imported, one PostGIS
query finds every Planned, Accepted or Activated operation whose stored volumes (reservation or
contract) meet the change in 4D; the domain's test (:func:`app.domain.contracts.check.zone_meets`, local
metres) confirms each candidate. Then, in the same transaction:

* **Planned**: its route is marked stale and its route version bumped, so the contract job re-plans it
  before any commit (a job already simulating the old route fails its route-version check and re-plans).
* **Accepted, not yet departed**: the same, and a contract job is queued (procrastinate, same
  transaction). The job re-plans inside the original departure window, simulates and commits the new
  contract; until then the old contract stays published and reserved. The OVN changes at the commit and
  the operator gets events (``replan`` now, ``replanned`` or the rejection later). No route: Rejected
  with the reason and the constraint's id.
* **Activated** (or Accepted but already departed), and operations planned through the flight_planning
  interface (their volumes are the driver's, not a route of ours): flagged, not moved; the operator gets an
  ``airspace_change`` event and subscribed USSs a notification of the intent.

An import that lowers a vertiport's pads (or removes the vertiport) propagates the same way: a booked
take-off or landing slot on a pad that no longer exists moves to a free pad when one is free over its
time, else its operation is re-planned (Planned, Accepted not departed) or flagged, with the reason.

A deleted constraint frees airspace and invalidates nothing: the operations it still meets (a pending
re-plan's) are only listed. Every change is logged with what was done (``airspace_changes``).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any
from uuid import UUID

from app.domain.airspace import Airspace, NoFlyZone
from app.domain.contracts.check import zone_meets
from app.domain.geo import LocalFrame
from app.domain.pads import DEPARTURE, PadBook, PadSpec
from app.services.context import ServiceContext
from app.services.conversions import constraint_nfz, operational_volume
from app.services.operations.events import record_event
from app.services.ports import UnitOfWork
from app.services.records.airspace import ConstraintRecord
from app.services.records.operations import (
    CONTRACT_TASK,
    Flag,
    OperationRecord,
    OperationState,
    PendingReplan,
    VolumeKind,
    VolumeRecord,
)
from app.services.uss import publishing

LIVE = (OperationState.PLANNED, OperationState.ACCEPTED, OperationState.ACTIVATED)
KINDS = (VolumeKind.RESERVATION, VolumeKind.CONTRACT)


@dataclass(frozen=True)
class Affected:
    """One operation a change met: its state then and what was done (``replan``: re-planned before its
    first commit; ``replan_queued``: a re-plan job queued; ``flagged``; ``listed``: nothing to do)."""

    operation_id: UUID
    state: str
    action: str
    reason: str

    def as_json(self) -> dict[str, Any]:
        return {
            "operation_id": str(self.operation_id),
            "state": self.state,
            "action": self.action,
            "reason": self.reason,
        }


def _met(
    hits: Iterable[tuple[UUID, str, VolumeRecord, NoFlyZone]], frame: LocalFrame
) -> dict[UUID, list[str]]:
    """Operation id -> the ids of the zones its volumes meet, by the domain's exact test."""
    out: dict[UUID, list[str]] = {}
    for op_id, _, rec, zone in hits:
        if zone_meets(operational_volume(rec, frame, with_ellipses=False), zone):
            ids = out.setdefault(op_id, [])
            if zone.id not in ids:
                ids.append(zone.id)
    return out


def on_constraint(uow: UnitOfWork, ctx: ServiceContext, rec: ConstraintRecord, kind: str) -> list[Affected]:
    """Propagate a created, changed (``rec`` is the new version) or deleted constraint."""
    frame = ctx.view.base_airspace.frame
    rows = uow.airspace_changes.volumes_meeting_area(
        rec.extent, [s.value for s in LIVE], [k.value for k in KINDS]
    )
    zone = constraint_nfz(rec, frame)
    met = _met(((op_id, st, v, zone) for op_id, st, v in rows), frame)
    reason = f"constraint {rec.id} ({rec.name})"
    if kind == "constraint_deleted":
        affected = [_listed(uow, op_id, f"{reason} was deleted") for op_id in met]
    else:
        affected = [
            _handle(uow, ctx, op_id, "constraint", rec.id, f"{reason} meets its volumes") for op_id in met
        ]
    uow.airspace_changes.log(kind, [a.as_json() for a in affected], constraint_id=rec.id)
    return affected


def on_airspace(
    uow: UnitOfWork, ctx: ServiceContext, airspace_id: int, airspace: Airspace, version: int | None = None
) -> list[Affected]:
    """Propagate a newly imported airspace (``airspace``, stored as ``airspace_id``): its NFZs."""
    rows = uow.airspace_changes.volumes_meeting_nfzs(
        airspace_id, [s.value for s in LIVE], [k.value for k in KINDS]
    )
    zones = {z.id: z for z in airspace.nfzs}
    hits = ((op_id, st, v, zones[nfz]) for op_id, st, nfz, v in rows if nfz in zones)
    met = _met(hits, airspace.frame)
    why = {
        op_id: [f"NFZ {', '.join(ids)} of the new airspace meets its volumes"] for op_id, ids in met.items()
    }
    for op_id, reason in _pad_misfits(uow, ctx, airspace).items():
        why.setdefault(op_id, []).append(reason)
    affected = [
        _handle(uow, ctx, op_id, "airspace", None, "; ".join(reasons)) for op_id, reasons in why.items()
    ]
    uow.airspace_changes.log("airspace_imported", [a.as_json() for a in affected], airspace_version=version)
    return affected


def _pad_misfits(uow: UnitOfWork, ctx: ServiceContext, airspace: Airspace) -> dict[UUID, str]:
    """Fit the booked pad slots to the new airspace's pad counts: a slot on a pad beyond its vertiport's
    count moves to the lowest pad free over its time; the operations whose slot fits no pad, why."""
    specs = ctx.view.pad_specs(airspace)
    if not ctx.settings.planning.pads:
        return {}
    out: dict[UUID, str] = {}
    seq = uow.next_seq()
    for vid in uow.pads.vertiports():
        n = specs[vid].pads if vid in specs else 0
        rows = uow.pads.at_vertiport(vid)
        book = PadBook({vid: PadSpec(n, 0.0)})
        book.add(s for _, s in rows if s.pad <= n)
        for slot_id, s in rows:
            if s.pad <= n:
                continue
            pad = book.free_pad(vid, s.start, s.end, exclude=s.owner) if n else None
            if pad is None:
                have = f"now has {n} pad(s)" if n else "is no longer in the airspace"
                what = "take-off" if s.movement == DEPARTURE else "landing"
                out.setdefault(UUID(s.owner), f"vertiport {vid!r} {have}: its {what} slot no longer fits")
                continue
            uow.pads.move(slot_id, pad, seq)
            book.add([replace(s, pad=pad)])
    return out


def _listed(uow: UnitOfWork, op_id: UUID, reason: str) -> Affected:
    op = uow.operations.get(op_id)
    return Affected(op_id, op.state.value if op is not None else "?", "listed", reason)


def _handle(
    uow: UnitOfWork,
    ctx: ServiceContext,
    op_id: UUID,
    cause: str,
    constraint_id: UUID | None,
    reason: str,
) -> Affected:
    op = uow.operations.get(op_id, for_update=True)
    assert op is not None
    now = time.time()
    departed = op.departure is not None and op.departure <= now
    if op.intent.get("source") == "flight_planning":  # the test driver's own volumes: never re-planned
        return _flag(uow, ctx, op, constraint_id, reason, now)
    if op.state is OperationState.PLANNED or (op.state is OperationState.ACCEPTED and not departed):
        return _replan(uow, ctx, op, cause, constraint_id, reason, now)
    return _flag(uow, ctx, op, constraint_id, reason, now)


def _pending(
    prior: PendingReplan | None, cause: str, constraint_id: UUID | None, reason: str, now: float
) -> PendingReplan:
    """The re-plan a change asks for; a pending modification stays one (with what it would restore)."""
    if prior is not None and prior.cause == "modification":
        cause = prior.cause
    return PendingReplan(cause, now, reason, constraint_id, None if prior is None else prior.previous)


def _replan(
    uow: UnitOfWork,
    ctx: ServiceContext,
    op: OperationRecord,
    cause: str,
    constraint_id: UUID | None,
    reason: str,
    now: float,
) -> Affected:
    seq = uow.next_seq()
    marked = replace(
        op,
        route_stale=True,
        route_version=op.route_version + 1,  # a job simulating the old route cannot commit it
        replan=_pending(op.replan, cause, constraint_id, reason, now),
        replans=0 if op.state is OperationState.ACCEPTED else op.replans,
        updated_at=now,
        seq=seq,
    )
    uow.operations.save(marked)
    payload: dict[str, Any] = {"cause": cause, "reason": reason}
    if constraint_id is not None:
        payload["constraint_id"] = str(constraint_id)
    if op.state is OperationState.PLANNED:  # its contract job (queued or running) re-plans it
        record_event(uow, marked, "replan", payload)
        return Affected(op.id, op.state.value, "replan", reason)
    job_id = uow.jobs.defer(
        CONTRACT_TASK,
        ctx.settings.worker.queue,
        {"operation_id": str(op.id)},
        lock=str(op.id),
        priority=op.priority,
    )
    uow.operations.set_job(op.id, job_id)
    record_event(uow, marked, "replan", {**payload, "job_id": job_id})
    return Affected(op.id, op.state.value, "replan_queued", reason)


def _flag(
    uow: UnitOfWork,
    ctx: ServiceContext,
    op: OperationRecord,
    constraint_id: UUID | None,
    reason: str,
    now: float,
) -> Affected:
    flagged = replace(op, flagged=Flag(reason, now, constraint_id))
    uow.operations.save(flagged)
    payload: dict[str, Any] = {"reason": reason, "flagged": True}
    if constraint_id is not None:
        payload["constraint_id"] = str(constraint_id)
    record_event(uow, flagged, "airspace_change", payload)
    contract = uow.volumes.of(op.id, VolumeKind.CONTRACT)
    if contract:
        publishing.on_operation_published(uow, flagged, contract, ctx.settings.uss)
    return Affected(op.id, op.state.value, "flagged", reason)


def affected_out(affected: Sequence[Affected]) -> list[dict[str, Any]]:
    return [a.as_json() for a in affected]
