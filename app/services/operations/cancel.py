"""Use case: cancel an operation and free its volumes."""

from __future__ import annotations

from uuid import UUID

from app.services.context import ServiceContext
from app.services.errors import Conflict, NotFound
from app.services.operations.lifecycle import end_operation
from app.services.records.operations import OperationRecord, OperationState


def cancel_operation(
    ctx: ServiceContext, operation_id: UUID, owner: str | None = None, ovn: str | None = None
) -> OperationRecord:
    """Planned or Accepted -> Cancelled (volumes deleted). 404 unknown, 409 already ended or stale ``ovn``."""
    with ctx.locked() as uow:
        op = uow.operations.get(operation_id, for_update=True)
        if op is None:
            raise NotFound(f"operation {operation_id} not found")
        if owner is not None and op.owner != owner:
            raise NotFound(f"operation {operation_id} not found")
        if ovn is not None and ovn != op.ovn:
            raise Conflict(f"operation {operation_id}: OVN {ovn!r} is stale (it changed since)")
        if not op.state.live:
            raise Conflict(f"operation {operation_id} has already ended ({op.state.value})")
        return end_operation(uow, op, OperationState.CANCELLED, None)
