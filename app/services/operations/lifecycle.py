"""Every state change of our operations, and the OVN that marks each one.

Planned (stored with a reservation) -> Accepted (contract committed) or Rejected; Planned, Accepted or
in flight -> Cancelled. In flight: Accepted -> Activated by its operator (:func:`activate`, inside the
activation window around the departure); Activated <-> Nonconforming -> Contingent by the conformance
monitor (:func:`publish_flight_state`, called by :mod:`app.services.flight.off_nominal`) or by the F3548
``PUT .../f3548_state`` (:func:`change_state`); any of them -> Ended (:func:`end_flight`), which frees
the volumes. Each change takes a new OVN and version, is stamped with the transaction's change
sequence, and tells subscribers (through :mod:`app.services.uss.publishing`, same transaction), waiting
clients and, for flights, the operator (:func:`app.services.operations.events.record_event`). Call these
holding
the airspace lock.

Activation window: from ``CONFORMANCE_ACTIVATE_BEFORE_S`` (600 s) before the departure to
``CONFORMANCE_ACTIVATE_AFTER_S`` (300 s) after it.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Sequence
from dataclasses import replace
from uuid import UUID

from app.domain.flight.states import CONTINGENT_IS_FINAL
from app.services.context import ServiceContext
from app.services.errors import Conflict, InvalidInput, NotFound, NotManager
from app.services.operations.events import record_event
from app.services.ports import UnitOfWork
from app.services.records.flight import FlightStatus
from app.services.records.operations import (
    JobStage,
    OperationRecord,
    OperationState,
    RouteRecord,
    VolumeKind,
    VolumeRecord,
)
from app.services.uss import publishing
from app.settings import ConformanceSettings, UssSettings

# F3548 lifecycle: Accepted -> Activated; Activated <-> Nonconforming; either -> Contingent; ended by delete.
# Contingent is final: F3548 has it transition to Ended only (app.domain.flight.states).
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
    uow.pads.delete_for(op.id)  # its vertiport pad slots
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
    uow: UnitOfWork,
    op: OperationRecord,
    volumes: list[VolumeRecord],
    seq: int,
    uss: UssSettings,
    flight_model: dict | None = None,
    prepared: object | None = None,
) -> OperationRecord:
    """Accepted: the contract's volumes replace the reservation; subscribers are notified.

    ``flight_model``: the contract's promise (:class:`app.domain.flight.model.FlightModel` JSON),
    stored with the operation (the conformance monitor checks it); None keeps the stored one.
    ``prepared``: the volumes' rows from ``uow.volumes.prepare`` (converted before the lock).
    """
    uow.volumes.replace(op.id, volumes, seq, prepared)
    now = time.time()
    accepted = replace(
        op,
        state=OperationState.ACCEPTED,
        flight_model=flight_model if flight_model is not None else op.flight_model,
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
    """Move one of our published operations along the F3548 lifecycle; the OVN and version change.

    404 unknown (or not the owner's), 409 not published, stale ``ovn`` or a transition F3548 forbids.
    Subscribers are notified and the operator gets an event in the same transaction. Declared
    Nonconforming or Contingent without telemetry, the intent publishes its contract volumes as its
    off-nominal volumes.
    """
    if new_state not in TRANSITIONS:
        raise InvalidInput(f"state must be one of {', '.join(TRANSITIONS)}")
    with ctx.locked() as uow:
        op = uow.operations.get(operation_id, for_update=True)
        if op is None or op.owner != owner:
            raise NotFound(f"operation {operation_id} not found")
        if not op.state.published:
            raise Conflict(f"operation {operation_id} is {op.state.value}: it has no F3548 state")
        if ovn != op.ovn:
            raise Conflict(f"operation {operation_id}: OVN {ovn!r} is stale (it changed since)")
        current = op.state.value
        if new_state not in TRANSITIONS[current]:
            final = f". {CONTINGENT_IS_FINAL}" if current == "Contingent" else " (end an intent with DELETE)"
            raise Conflict(f"F3548 does not allow {current} -> {new_state}{final}")
        state = OperationState(new_state)
        status = uow.flight.get(operation_id) or FlightStatus()
        now = time.time()
        uow.flight.save(
            operation_id,
            replace(
                status,
                activated_at=status.activated_at or now,
                nonconforming_since=None
                if state is OperationState.ACTIVATED
                else status.nonconforming_since or now,
                conformance_reason=None if state is OperationState.ACTIVATED else "declared by the operator",
            ),
        )
        reason = "declared by the operator"
        if state is OperationState.CONTINGENT:
            reason += f". {CONTINGENT_IS_FINAL}"
        changed = publish_flight_state(uow, op, state, ctx.settings.uss, reason)
        return changed, new_state


# -------------------------------------------------------------------- the operation in flight (issue 12)


def _owned(uow: UnitOfWork, operation_id: UUID, owner: str | None, ovn: str) -> OperationRecord:
    """The operation, locked: 404 unknown, 403 another operator's (``owner`` None: no check), 409 stale."""
    op = uow.operations.get(operation_id, for_update=True)
    if op is None:
        raise NotFound(f"operation {operation_id} not found")
    if owner is not None and op.owner != owner:
        raise NotManager(f"operation {operation_id} belongs to another operator")
    if ovn != op.ovn:
        raise Conflict(f"operation {operation_id}: OVN {ovn!r} is stale (it changed since)")
    return op


def activation_window(op: OperationRecord, settings: ConformanceSettings) -> tuple[float, float]:
    """[departure - CONFORMANCE_ACTIVATE_BEFORE_S, departure + CONFORMANCE_ACTIVATE_AFTER_S], POSIX s."""
    dep = op.departure if op.departure is not None else op.earliest_departure
    return dep - settings.activate_before_s, dep + settings.activate_after_s


def activate(ctx: ServiceContext, operation_id: UUID, owner: str | None, ovn: str) -> OperationRecord:
    """Accepted -> Activated by its owner with the current OVN, inside the activation window (409
    otherwise). Subscribers are notified and the operator gets an event, in the same transaction."""
    settings = ctx.settings.conformance
    now = time.time()
    with ctx.locked() as uow:
        op = _owned(uow, operation_id, owner, ovn)
        if op.state is not OperationState.ACCEPTED:
            raise Conflict(f"operation {operation_id} is {op.state.value}: only an Accepted one is activated")
        t0, t1 = activation_window(op, settings)
        if not t0 <= now <= t1:
            when = f"opens in {t0 - now:.0f} s" if now < t0 else f"closed {now - t1:.0f} s ago"
            raise Conflict(
                f"operation {operation_id}: the activation window {when} ({settings.activate_before_s:g} s "
                f"before to {settings.activate_after_s:g} s after the departure)"
            )
        status = uow.flight.get(operation_id) or FlightStatus()
        uow.flight.save(operation_id, replace(status, activated_at=now, nonconforming_since=None))
        return publish_flight_state(uow, op, OperationState.ACTIVATED, ctx.settings.uss, "activated")


def end_flight(ctx: ServiceContext, operation_id: UUID, owner: str | None, ovn: str) -> OperationRecord:
    """Accepted or in flight -> Ended by its owner with the current OVN: the volumes are freed for
    planning from this commit on (deletion notified to subscribers; an operator event)."""
    with ctx.locked() as uow:
        op = _owned(uow, operation_id, owner, ovn)
        if not op.state.published:
            raise Conflict(
                f"operation {operation_id} is {op.state.value}: only an accepted or flying one ends"
            )
        status = uow.flight.get(operation_id) or FlightStatus()
        uow.flight.save(operation_id, replace(status, ended_at=time.time()))
        ended = end_operation(uow, op, OperationState.ENDED, None)
        record_event(
            uow, ended, "state", {"from": op.state.value, "to": ended.state.value, "reason": "ended"}
        )
        return ended


def publish_flight_state(
    uow: UnitOfWork,
    op: OperationRecord,
    state: OperationState,
    uss: UssSettings,
    reason: str | None,
    off_nominal: Sequence[VolumeRecord] = (),
) -> OperationRecord:
    """A published operation takes ``state`` (possibly the same one, with new off-nominal volumes).

    ``off_nominal``: the off-nominal volumes published from now on, replacing any before (empty: none;
    the planner avoids them from this commit on). New OVN and version, stamped with the change
    sequence; subscribers notified and the operator told (same transaction).
    """
    seq = uow.next_seq()
    stored = uow.volumes.of(op.id)
    nominal = [v for v in stored if v.kind is not VolumeKind.OFF_NOMINAL]
    off = [] if not off_nominal else list(off_nominal)
    if off or any(v.kind is VolumeKind.OFF_NOMINAL for v in stored):
        uow.volumes.replace_kind(op.id, VolumeKind.OFF_NOMINAL, off, seq)
    changed = replace(op, state=state, ovn=new_ovn(), version=op.version + 1, updated_at=time.time(), seq=seq)
    uow.operations.save(changed)
    publishing.on_operation_published(uow, changed, nominal + off, uss)
    if state is not op.state:
        record_event(uow, changed, "state", {"from": op.state.value, "to": state.value, "reason": reason})
    return changed
