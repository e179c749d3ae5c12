"""Operations that end on their own: a Planned or Accepted operation whose last volume ended more than
``OPERATIONS_EXPIRE_AFTER_S`` ago is Ended with the reason "expired" (the janitor's rule, run by
:func:`app.services.flight.past_end.end_past_their_end` with the flights' own rule).

Ending it frees its volumes for planning from this commit on (every process's occupancy index drops it
through the change sequence), deletes its F3548 intent (subscribers get the notification without an
operational intent, in the same transaction) and tells its operator (a ``state`` event).
"""

from __future__ import annotations

from app.services.operations.events import record_event
from app.services.operations.lifecycle import end_operation
from app.services.ports import UnitOfWork
from app.services.records.operations import OperationRecord, OperationState

EXPIRED = "expired"
WAITING = (OperationState.PLANNED, OperationState.ACCEPTED)


def expire(uow: UnitOfWork, op: OperationRecord) -> OperationRecord:
    """Planned or Accepted -> Ended ("expired"); the caller holds the airspace lock and the row."""
    assert op.state in WAITING, op.state
    ended = end_operation(uow, op, OperationState.ENDED, EXPIRED)
    record_event(uow, ended, "state", {"from": op.state.value, "to": ended.state.value, "reason": EXPIRED})
    return ended
