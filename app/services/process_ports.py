"""The process's ports beside storage: the decision waiter, the foreign-intent observers and the
metrics the use cases report to (``typing.Protocol``s the composition root fills in)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from app.services.ports import UnitOfWork
from app.services.records.operations import ForeignIntentRecord


class DecisionWaiter(Protocol):
    """Blocks until ``decided()`` is true (re-checked on each decision notice) or ``timeout_s`` passes."""

    def __call__(self, operation_id: str, decided: Callable[[], bool], timeout_s: float) -> bool: ...


class ForeignIntentObserver(Protocol):
    """Told of each peer intent stored (created or updated), inside the storing transaction.

    The composition root wires the flight_planning interface's user notifications here (SCD0095), so
    the F3548 side does not import the interface that is its client."""

    def __call__(self, uow: UnitOfWork, intent: ForeignIntentRecord, /) -> object: ...


class Metrics(Protocol):
    """What the use cases measure (seconds, counts); the composition root wires Prometheus here.

    Label values are from bounded sets: a use case is its module (``operations.submit``), a stage a
    :class:`~app.services.records.operations.JobStage` value, never an operation id."""

    def lock_waited(self, use_case: str, seconds: float) -> None: ...
    def lock_held(self, use_case: str, seconds: float) -> None: ...
    def planned(self, seconds: float, expansions: int, found: bool) -> None: ...
    def job_stage(self, stage: str, seconds: float) -> None: ...
    def aircraft_simulated(self, count: int) -> None: ...
    def conformance_transition(self, from_state: str, to_state: str) -> None: ...
    def telemetry_ingested(self, reports: int) -> None: ...
    def telemetry_refused(self, reports: int, reason: str) -> None: ...
    def view_synced(self, kind: str, seconds: float) -> None: ...
