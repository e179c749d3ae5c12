"""Ports: what the use cases need from the outside, as ``typing.Protocol``s (adapters implement them).

The unit of work is one database transaction with its repositories; the use cases only ever reach
storage through it. Geometry WGS84 lon/lat (shapely, degrees), times POSIX seconds, altitudes metres
W84, as in :mod:`app.services.model`. The adapters may import this module and the records (and nothing
else of ``app.services``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from types import TracebackType
from typing import Any, Protocol
from uuid import UUID

from shapely.geometry import Polygon

from app.domain.airspace import Airspace
from app.services.flight_planning_model import FlightPlanRecord, UserNotificationRecord
from app.services.flight_records import (
    FlightStatus,
    OperatorEvent,
    PositionReport,
    TelemetryRecord,
)
from app.services.model import (
    AirspaceState,
    ConstraintRecord,
    ForeignIntentRecord,
    JobStage,
    JobStatus,
    OperationRecord,
    OperationState,
    StoredAirspace,
    SubscriptionRecord,
    VolumeKind,
    VolumeRecord,
)

JsonDict = dict[str, Any]


class StateRepository(Protocol):
    def lock(self) -> AirspaceState: ...
    def peek(self) -> AirspaceState: ...
    def bump(self, new_airspace_id: int | None = None) -> int: ...


class AirspaceRepository(Protocol):
    def add(self, scenario: JsonDict, airspace: Airspace, clearance_m: float) -> int: ...
    def get(self, airspace_id: int) -> StoredAirspace | None: ...


class ConstraintRepository(Protocol):
    def add(self, rec: ConstraintRecord) -> None: ...
    def delete(self, constraint_id: UUID, seq: int) -> bool: ...
    def get(self, constraint_id: UUID) -> ConstraintRecord | None: ...
    def active(self) -> list[ConstraintRecord]: ...
    def changed_since(self, seq: int) -> list[ConstraintRecord]: ...


class OperationRepository(Protocol):
    def add(self, rec: OperationRecord) -> None: ...
    def save(self, rec: OperationRecord) -> None: ...
    def set_job(self, operation_id: UUID, job_id: int) -> None: ...
    def set_stage(self, operation_id: UUID, stage: JobStage, progress: int) -> None: ...
    def get(self, key: UUID, for_update: bool = False) -> OperationRecord | None: ...
    def list(
        self, state: OperationState | None = None, owner: str | None = None, limit: int = 100, offset: int = 0
    ) -> list[OperationRecord]: ...
    def changed_since(self, seq: int) -> list[tuple[UUID, OperationState]]: ...
    def live_ids(self) -> list[UUID]: ...
    def overdue(self, now: float) -> list[UUID]: ...
    def with_dead_jobs(self) -> list[tuple[UUID, str]]: ...


class VolumeRepository(Protocol):
    def replace(self, operation_id: UUID, volumes: Sequence[VolumeRecord], seq: int) -> None: ...
    def replace_kind(
        self, operation_id: UUID, kind: VolumeKind, volumes: Sequence[VolumeRecord], seq: int
    ) -> None: ...
    def delete_for(self, operation_id: UUID) -> None: ...
    def for_operations(self, operation_ids: Iterable[UUID]) -> dict[UUID, list[VolumeRecord]]: ...
    def of(self, operation_id: UUID, kind: VolumeKind | None = None) -> list[VolumeRecord]: ...
    def query_4d(
        self,
        area: Polygon,
        time_start: float,
        time_end: float,
        altitude_lower_m: float,
        altitude_upper_m: float,
        kinds: Sequence[VolumeKind],
        exclude_operation: UUID | None = None,
        limit: int = 1000,
    ) -> list[VolumeRecord]: ...


class JobRepository(Protocol):
    def defer(
        self, task_name: str, queue: str, args: JsonDict, lock: str | None = None, priority: int = 0
    ) -> int: ...
    def status(self, job_id: int) -> JobStatus | None: ...
    def cancel_pending(self, job_id: int) -> None: ...
    def live_workers(self, within_s: float) -> int: ...


class ForeignIntentRepository(Protocol):
    def get(self, key: UUID, for_update: bool = False) -> ForeignIntentRecord | None: ...
    def upsert(self, rec: ForeignIntentRecord, seq: int) -> None: ...
    def mark_deleted(self, intent_id: UUID, seq: int) -> bool: ...
    def live(self) -> list[ForeignIntentRecord]: ...
    def changed_since(self, seq: int) -> list[ForeignIntentRecord]: ...
    def overlapping(self, area: Polygon, time_start: float, time_end: float) -> list[ForeignIntentRecord]: ...


class SubscriptionRepository(Protocol):
    def get(self, key: UUID, for_update: bool = False) -> SubscriptionRecord | None: ...
    def save(self, rec: SubscriptionRecord) -> None: ...
    def delete(self, subscription_id: UUID) -> None: ...
    def matching(self, volumes: Sequence[VolumeRecord]) -> list[SubscriptionRecord]: ...
    def next_notification_index(self, subscription_id: UUID) -> int: ...


class OutboxWriter(Protocol):
    def add(
        self, subscription_id: UUID | None, peer_base_url: str, intent_id: UUID, payload: JsonDict
    ) -> None: ...


class TelemetryRepository(Protocol):
    def add_batch(
        self, operation_id: UUID, reports: Sequence[PositionReport], conforming: Sequence[bool]
    ) -> int: ...
    def lock_operation(self, operation_id: UUID) -> tuple[OperationRecord, FlightStatus] | None: ...
    def after(
        self, operation_id: UUID, after: float | None = None, limit: int = 1000
    ) -> list[TelemetryRecord]: ...
    def latest(self, operation_id: UUID) -> TelemetryRecord | None: ...
    def latest_of(self, operation_ids: list[UUID]) -> dict[UUID, TelemetryRecord]: ...


class OperatorEventRepository(Protocol):
    def add(self, owner: str, operation_id: UUID | None, kind: str, payload: JsonDict) -> OperatorEvent: ...
    def after(self, owner: str, after_id: int = 0, limit: int = 1000) -> list[OperatorEvent]: ...
    def of_operation(
        self, operation_id: UUID, after_id: int = 0, limit: int = 1000
    ) -> list[OperatorEvent]: ...


class FlightStatusRepository(Protocol):
    def get(self, operation_id: UUID) -> FlightStatus | None: ...
    def save(self, operation_id: UUID, status: FlightStatus) -> None: ...
    def touch_report(self, operation_id: UUID, last_report_at: float) -> None: ...
    def silent(self, states: list[str], before: float) -> list[UUID]: ...


class AirspaceChangeRepository(Protocol):
    """Propagation of airspace changes (issue 14): the live operations' volumes a change meets, the
    change log, constraints changed in place."""

    def volumes_meeting_area(
        self,
        area_wkt: str,
        time_start: float,
        time_end: float,
        altitude_lower_m: float | None,
        altitude_upper_m: float | None,
        states: Sequence[str],
        kinds: Sequence[str],
    ) -> list[tuple[UUID, str, VolumeRecord]]: ...
    def volumes_meeting_nfzs(
        self, airspace_id: int, states: Sequence[str], kinds: Sequence[str]
    ) -> list[tuple[UUID, str, str, VolumeRecord]]: ...
    def volumes_meeting_each(
        self,
        areas: Sequence[tuple[str, float, float, float, float]],
        kinds: Sequence[str],
        exclude_operation: UUID | None = None,
    ) -> list[tuple[int, VolumeRecord]]: ...
    def log(
        self,
        kind: str,
        affected: list[JsonDict],
        constraint_id: UUID | None = None,
        airspace_version: int | None = None,
    ) -> int: ...
    def changes(self, constraint_id: UUID | None = None, limit: int = 100) -> list[JsonDict]: ...
    def stuck_replans(self, before: float) -> list[tuple[UUID, str]]: ...
    def update_constraint(self, rec: ConstraintRecord) -> bool: ...


class FlightPlanRepository(Protocol):
    def get(self, key: UUID, for_update: bool = False) -> FlightPlanRecord | None: ...
    def save(self, rec: FlightPlanRecord) -> None: ...
    def delete(self, flight_plan_id: UUID) -> bool: ...
    def with_operations(self, operation_ids: list[UUID]) -> list[FlightPlanRecord]: ...


class PlanningRequestRepository(Protocol):
    def get(self, request_id: str) -> tuple[str, UUID | None, JsonDict] | None: ...
    def add(self, request_id: str, kind: str, flight_plan_id: UUID | None, response: JsonDict) -> bool: ...


class UserNotificationRepository(Protocol):
    def add(self, owner: str, rec: UserNotificationRecord) -> None: ...
    def between(
        self, owner: str | None, t0: float, t1: float, limit: int = 10_000
    ) -> list[UserNotificationRecord]: ...


class UssReportRepository(Protocol):
    def add(self, report_id: str, reporter: str, report: JsonDict) -> None: ...
    def get(self, report_id: str) -> tuple[str, JsonDict] | None: ...


class UnitOfWork(Protocol):
    """One transaction: commits when the ``with`` block ends normally, rolls back on an exception."""

    state: StateRepository
    airspaces: AirspaceRepository
    constraints: ConstraintRepository
    operations: OperationRepository
    volumes: VolumeRepository
    jobs: JobRepository
    foreign_intents: ForeignIntentRepository
    subscriptions: SubscriptionRepository
    outbox: OutboxWriter
    telemetry: TelemetryRepository
    events: OperatorEventRepository
    flight: FlightStatusRepository
    flight_plans: FlightPlanRepository  # flight_planning v1 (issue 15)
    planning_requests: PlanningRequestRepository
    user_notifications: UserNotificationRepository
    uss_reports: UssReportRepository
    airspace_changes: AirspaceChangeRepository

    def __enter__(self) -> UnitOfWork: ...
    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None: ...
    def lock(self) -> AirspaceState:
        """Take the airspace lock for the rest of the transaction (idempotent)."""
        ...

    def next_seq(self, new_airspace_id: int | None = None) -> int:
        """The change sequence number of this transaction (takes the lock)."""
        ...

    def notify_decided(self, operation_id: str) -> None:
        """Wake clients waiting for this operation's decision when the transaction commits."""
        ...

    def notify_event(self, owner: str, event_id: int) -> None:
        """Wake the owner's event streams (every API replica) when the transaction commits."""
        ...

    def schema_revisions(self) -> tuple[str | None, str]:
        """(current, head) migration revision of the database."""
        ...


UnitOfWorkFactory = Callable[[], UnitOfWork]


class DecisionWaiter(Protocol):
    """Blocks until ``decided()`` is true (re-checked on each decision notice) or ``timeout_s`` passes."""

    def __call__(self, operation_id: str, decided: Callable[[], bool], timeout_s: float) -> bool: ...
