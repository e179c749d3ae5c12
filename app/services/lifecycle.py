"""Every state change of our operations, and the OVN that marks each one.

Planned (stored with a reservation) -> Accepted (contract committed) or Rejected; Planned or Accepted ->
Cancelled; an Accepted one moves along the F3548 lifecycle (:func:`change_state`). Each change takes a
new OVN and version, is stamped with the transaction's change sequence, and tells subscribers (through
:mod:`app.services.publishing`, same transaction) and waiting clients. Call these holding the airspace
lock.
"""

from __future__ import annotations

import secrets
import time
from dataclasses import replace
from uuid import UUID

from app.services import publishing
from app.services.context import ServiceContext
from app.services.errors import Conflict, InvalidInput, NotFound
from app.services.model import (
    JobStage,
    OperationRecord,
    OperationState,
    RouteRecord,
    VolumeKind,
    VolumeRecord,
)
from app.services.ports import UnitOfWork
from app.settings import UssSettings

# F3548 lifecycle: Accepted -> Activated; Activated <-> Nonconforming; either -> Contingent; ended by delete.
TRANSITIONS: dict[str, frozenset[str]] = {
    "Accepted": frozenset({"Activated"}),
    "Activated": frozenset({"Nonconforming", "Contingent"}),
    "Nonconforming": frozenset({"Activated", "Contingent"}),
    "Contingent": frozenset(),
}


def new_ovn() -> str:
    """An opaque OVN (changes on every modification of an operation)."""
    return secrets.token_urlsafe(16)


def end_operation(
    uow: UnitOfWork, op: OperationRecord, state: OperationState, reason: str | None
) -> OperationRecord:
    """Rejected or Cancelled: free the volumes and tell subscribers and waiting clients."""
    seq = uow.next_seq()
    publishing.on_operation_ending(uow, op)  # F3548 deletion notifications (same transaction)
    uow.volumes.delete_for(op.id)
    now = time.time()
    has_job = op.job_id is not None
    ended = replace(
        op,
        state=state,
        ovn=new_ovn(),
        version=op.version + 1,
        rejection_reason=reason,
        decided_at=op.decided_at or now,
        updated_at=now,
        job_stage=JobStage.DONE if has_job else op.job_stage,
        job_progress=100 if has_job else op.job_progress,
        seq=seq,
    )
    uow.operations.save(ended)
    if op.job_id is not None:
        uow.jobs.cancel_pending(op.job_id)
    uow.notify_decided(str(op.id))
    return ended


def accept_operation(
    uow: UnitOfWork, op: OperationRecord, volumes: list[VolumeRecord], seq: int, uss: UssSettings
) -> OperationRecord:
    """Accepted: the contract's volumes replace the reservation; subscribers are notified."""
    uow.volumes.replace(op.id, volumes, seq)
    now = time.time()
    accepted = replace(
        op,
        state=OperationState.ACCEPTED,
        ovn=new_ovn(),
        version=op.version + 1,
        decided_at=now,
        updated_at=now,
        job_stage=JobStage.DONE,
        job_progress=100,
        seq=seq,
    )
    uow.operations.save(accepted)
    publishing.on_operation_published(uow, accepted, volumes, uss)  # F3548 notifications (same transaction)
    uow.notify_decided(str(op.id))
    return accepted


def replanned(op: OperationRecord, route: RouteRecord, seq: int) -> OperationRecord:
    """Still Planned, on a new route (after a commit-time conflict)."""
    return replace(
        op,
        route=route,
        departure=route.departure,
        arrival=route.eta[-1],
        replans=op.replans + 1,
        ovn=new_ovn(),
        version=op.version + 1,
        updated_at=time.time(),
        job_stage=JobStage.REPLANNED,
        seq=seq,
    )


def change_state(
    ctx: ServiceContext, operation_id: UUID, owner: str, new_state: str, ovn: str
) -> tuple[OperationRecord, str]:
    """Move one of our Accepted operations along the F3548 lifecycle; the OVN and version change.

    404 unknown (or not the owner's), 409 not Accepted, stale ``ovn`` or a transition F3548 forbids.
    Subscribers are notified in the same transaction.
    """
    if new_state not in TRANSITIONS:
        raise InvalidInput(f"state must be one of {', '.join(TRANSITIONS)}")
    with ctx.locked() as uow:
        op = uow.operations.get(operation_id, for_update=True)
        if op is None or op.owner != owner:
            raise NotFound(f"operation {operation_id} not found")
        if op.state is not OperationState.ACCEPTED:
            raise Conflict(
                f"operation {operation_id} is {op.state.value}: only an Accepted one has an F3548 state"
            )
        if ovn != op.ovn:
            raise Conflict(f"operation {operation_id}: OVN {ovn!r} is stale (it changed since)")
        current = uow.intent_states.get(operation_id) or "Accepted"
        if new_state not in TRANSITIONS[current]:
            raise Conflict(f"F3548 does not allow {current} -> {new_state} (end an intent with DELETE)")
        seq = uow.next_seq()
        changed = replace(op, ovn=new_ovn(), version=op.version + 1, updated_at=time.time(), seq=seq)
        uow.operations.save(changed)
        uow.intent_states.set(operation_id, new_state)
        contract = uow.volumes.of(operation_id, VolumeKind.CONTRACT)
        publishing.on_operation_published(uow, changed, contract, ctx.settings.uss, new_state)
        return changed, new_state
