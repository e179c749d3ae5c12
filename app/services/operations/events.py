"""Operator events: state changes and conformance alerts of an operator's operations.

:func:`record_event` writes one event in the caller's transaction and NOTIFYs it at commit, so every
API replica's ``GET /events`` stream sees it (LISTEN/NOTIFY). Events are never changed; their ``id``
orders the stream and is the SSE ``Last-Event-ID``.

Kinds: ``state`` ({"from", "to", "reason"}), ``conformance`` ({"violations": [...]}),
``off_nominal`` ({"volumes": n}); other use cases may add their own (e.g. ``replanned``).
"""

from __future__ import annotations

from typing import Any
from uuid import UUID

from app.services.context import ServiceContext
from app.services.errors import NotFound
from app.services.ports import UnitOfWork
from app.services.records.flight import OperatorEvent
from app.services.records.operations import OperationRecord

MAX_PAGE = 1000


def record_event(uow: UnitOfWork, op: OperationRecord, kind: str, payload: dict[str, Any]) -> OperatorEvent:
    """Store an event for ``op``'s owner in ``uow``'s transaction; subscribers get it at commit."""
    event = uow.events.add(op.owner, op.id, kind, payload)
    uow.notify_event(op.owner, event.id)
    return event


def events_after(
    ctx: ServiceContext, owner: str, after_id: int = 0, limit: int = MAX_PAGE
) -> list[OperatorEvent]:
    """The owner's events with id > ``after_id``, oldest first."""
    with ctx.uow() as uow:
        return uow.events.after(owner, after_id, min(limit, MAX_PAGE))


def operation_events(
    ctx: ServiceContext, operation_id: UUID, owner: str | None, after_id: int = 0, limit: int = MAX_PAGE
) -> list[OperatorEvent]:
    """One operation's event history (404 unknown; ``owner`` set: 404 for another owner's)."""
    with ctx.uow() as uow:
        op = uow.operations.get(operation_id)
        if op is None or (owner is not None and op.owner != owner):
            raise NotFound(f"operation {operation_id} not found")
        return uow.events.of_operation(operation_id, after_id, min(limit, MAX_PAGE))


def event_out(e: OperatorEvent) -> dict[str, Any]:
    """The wire shape of one event (times RFC 3339)."""
    from datetime import UTC, datetime

    return {
        "id": e.id,
        "operation_id": None if e.operation_id is None else str(e.operation_id),
        "kind": e.kind,
        "time": datetime.fromtimestamp(e.time, UTC).isoformat().replace("+00:00", "Z"),
        "payload": e.payload,
    }
