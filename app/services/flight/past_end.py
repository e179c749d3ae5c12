"""The janitor's end of life: operations past their end are Ended, found by one indexed query a round.

* A Planned or Accepted operation whose last volume ended ``OPERATIONS_EXPIRE_AFTER_S`` ago (seconds)
  expires (:func:`app.services.operations.expiry.expire`).
* A flight (Activated, Nonconforming or Contingent) follows the monitor's rules while it reports and is
  never cut short then; once past its contract's end and silent for ``CONFORMANCE_END_SILENT_AFTER_S``
  (its last report, or its activation when it never reported), it is Ended with that reason.

The query (:meth:`app.services.ports.OperationRepository.past_end`) reads the partial index of live
operations by ``ends_at`` (the end of their last nominal volume): only those already past it, never a
scan of the table. At most ``OPERATIONS_EXPIRE_BATCH`` per round; the rest are ended the next round.
"""

from __future__ import annotations

import time
from dataclasses import replace

from app.services.context import ServiceContext
from app.services.operations.events import record_event
from app.services.operations.expiry import WAITING, expire
from app.services.operations.lifecycle import end_operation
from app.services.ports import UnitOfWork
from app.services.records.flight import FlightStatus
from app.services.records.operations import OperationRecord, OperationState


def end_past_their_end(ctx: ServiceContext, now: float | None = None) -> dict[str, int]:
    """End what is past its end (module docstring); returns {"expired": n, "silent_ended": m}."""
    now = time.time() if now is None else now
    silent_s = ctx.settings.conformance.end_silent_after_s
    expire_before = now - ctx.settings.operations.expire_after_s
    batch = ctx.settings.operations.expire_batch
    with ctx.uow() as uow:
        due = uow.operations.past_end(now, expire_before, now - silent_s, batch)
    done = {"expired": 0, "silent_ended": 0}
    if not due:
        return done
    with ctx.locked() as uow:  # again under the lock, for these alone: one may have changed since
        for op_id, state in uow.operations.past_end(
            now, expire_before, now - silent_s, batch, among=[i for i, _ in due]
        ):
            op = uow.operations.get(op_id, for_update=True)
            if op is None or op.state is not state:
                continue
            if op.state in WAITING:
                expire(uow, op)
                done["expired"] += 1
            elif _end_silent(uow, op, now, silent_s):
                done["silent_ended"] += 1
    return done


def _end_silent(uow: UnitOfWork, op: OperationRecord, now: float, silent_s: float) -> bool:
    """End a flight past its contract's end and silent for ``silent_s``, as checked again under its lock."""
    status = uow.flight.get(op.id) or FlightStatus()
    last = status.last_report_at or status.activated_at
    if last is None or now - last < silent_s:
        return False
    reason = f"silent for {now - last:.0f} s after the end of its contract"
    uow.flight.save(op.id, replace(status, ended_at=now))
    ended = end_operation(uow, op, OperationState.ENDED, reason)
    record_event(uow, ended, "state", {"from": op.state.value, "to": ended.state.value, "reason": reason})
    return True
