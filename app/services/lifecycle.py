"""State transitions shared by several use cases (call them holding the airspace lock)."""

from __future__ import annotations

import secrets
import time
from dataclasses import replace
from typing import Any

from app.services import uss
from app.services.model import OperationRecord, OperationState, RouteRecord


def new_ovn() -> str:
    """An opaque OVN (changes on every modification of an operation)."""
    return secrets.token_urlsafe(16)


def end_operation(
    uow: Any, op: OperationRecord, state: OperationState, reason: str | None
) -> OperationRecord:
    """Rejected or Cancelled: free the volumes and tell waiting clients."""
    seq = uow.next_seq()
    uss.on_operation_ending(uow, op)  # F3548 deletion notifications to subscribers (same transaction)
    uow.volumes.delete_for(op.id)
    now = time.time()
    ended = replace(
        op,
        state=state,
        ovn=new_ovn(),
        version=op.version + 1,
        rejection_reason=reason,
        decided_at=op.decided_at or now,
        updated_at=now,
        job_stage="done" if op.job_id is not None else op.job_stage,
        job_progress=100 if op.job_id is not None else op.job_progress,
        seq=seq,
    )
    uow.operations.save(ended)
    if op.job_id is not None:
        uow.jobs.cancel_pending(op.job_id)
    uow.notify_decided(str(op.id))
    return ended


def accept_operation(uow: Any, op: OperationRecord, volumes: list, seq: int) -> OperationRecord:
    uow.volumes.replace(op.id, volumes, seq)
    now = time.time()
    accepted = replace(
        op,
        state=OperationState.ACCEPTED,
        ovn=new_ovn(),
        version=op.version + 1,
        decided_at=now,
        updated_at=now,
        job_stage="done",
        job_progress=100,
        seq=seq,
    )
    uow.operations.save(accepted)
    uss.on_operation_published(uow, accepted, volumes)  # F3548 notifications (same transaction)
    uow.notify_decided(str(op.id))
    return accepted


def replanned(op: OperationRecord, route: RouteRecord, seq: int) -> OperationRecord:
    return replace(
        op,
        route=route,
        departure=route.departure,
        arrival=route.eta[-1],
        replans=op.replans + 1,
        ovn=new_ovn(),
        version=op.version + 1,
        updated_at=time.time(),
        job_stage="replanned",
        seq=seq,
    )
