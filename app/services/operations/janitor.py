"""Use case run by every worker's janitor: no operation stays Planned for ever, and no Accepted one
keeps a pending re-plan for ever (its change is then decided without a new contract:
:func:`app.services.operations.contract_commit.fail`)."""

from __future__ import annotations

import time

from app.services.context import ServiceContext
from app.services.operations.contract_commit import fail
from app.services.operations.lifecycle import end_operation
from app.services.records.operations import OperationState


def reject_stuck(ctx: ServiceContext) -> int:
    """Reject Planned operations past their deadline, or whose job ended without deciding them."""
    now = time.time()
    with ctx.uow() as uow:
        overdue = uow.operations.overdue(now)
        dead = uow.operations.with_dead_jobs()
        replans = uow.airspace_changes.stuck_replans(now - ctx.settings.worker.contract_timeout_s)
    if not overdue and not dead and not replans:
        return 0
    reasons = {op_id: f"no contract within {ctx.settings.worker.contract_timeout_s:g} s" for op_id in overdue}
    reasons.update({op_id: f"contract job ended ({status}) without a decision" for op_id, status in dead})
    n = 0
    with ctx.locked() as uow:
        for op_id, reason in reasons.items():
            op = uow.operations.get(op_id, for_update=True)
            if op is not None and op.state is OperationState.PLANNED:
                end_operation(uow, op, OperationState.REJECTED, reason)
                n += 1
        for op_id, reason in replans:
            op = uow.operations.get(op_id, for_update=True)
            if op is not None and op.state is OperationState.ACCEPTED and op.replan is not None:
                fail(uow, ctx, op, reason)  # a change's: Rejected; an operator's change: dropped
                n += 1
    return n
