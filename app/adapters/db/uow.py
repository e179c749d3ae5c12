"""Unit of work: one database transaction and the repositories bound to it."""

from __future__ import annotations

from types import TracebackType

from sqlalchemy import Connection, Engine, text

from app.adapters.db.airspace_change_repository import AirspaceChangeRepository
from app.adapters.db.flight_planning_repositories import (
    FlightPlanRepository,
    PlanningRequestRepository,
    UserNotificationRepository,
    UssReportRepository,
)
from app.adapters.db.pad_repository import PadSlotRepository
from app.adapters.db.repositories import (
    AirspaceRepository,
    ConstraintRepository,
    JobRepository,
    OperationRepository,
    StateRepository,
    VolumeRepository,
)
from app.adapters.db.telemetry_repository import (
    FlightStatusRepository,
    OperatorEventRepository,
    TelemetryRepository,
)
from app.adapters.db.uss_repositories import (
    ForeignIntentRepository,
    OutboxWriter,
    SubscriptionRepository,
)
from app.services import ports
from app.services.records.airspace import AirspaceState

NOTIFY_CHANNEL = "uam_operation_decided"
EVENTS_CHANNEL = "uam_operator_events"  # payload "<owner> <event id>" (app.adapters.db.event_listener)


class UnitOfWork:
    """``with UnitOfWork(engine) as uow: ...`` commits on success and rolls back on an exception.

    ``lock()`` takes the airspace lock for the rest of the transaction; ``next_seq()`` stamps changes
    (it takes the lock itself when needed, and returns the same number for the whole transaction).
    """

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.conn: Connection | None = None
        self._seq: int | None = None
        self._locked: AirspaceState | None = None
        self._notify: list[str] = []
        self._events: list[str] = []

    def __enter__(self) -> UnitOfWork:
        self.conn = self.engine.connect()
        self.conn.begin()
        c = self.conn
        self.state: ports.StateRepository = StateRepository(c)
        self.airspaces: ports.AirspaceRepository = AirspaceRepository(c)
        self.constraints: ports.ConstraintRepository = ConstraintRepository(c)
        self.operations: ports.OperationRepository = OperationRepository(c)
        self.volumes: ports.VolumeRepository = VolumeRepository(c)
        self.pads: ports.PadSlotRepository = PadSlotRepository(c)
        self.jobs: ports.JobRepository = JobRepository(c)
        self.foreign_intents: ports.ForeignIntentRepository = ForeignIntentRepository(c)
        self.subscriptions: ports.SubscriptionRepository = SubscriptionRepository(c)
        self.outbox: ports.OutboxWriter = OutboxWriter(c)
        self.telemetry: ports.TelemetryRepository = TelemetryRepository(c)
        self.events: ports.OperatorEventRepository = OperatorEventRepository(c)
        self.flight: ports.FlightStatusRepository = FlightStatusRepository(c)
        self.flight_plans: ports.FlightPlanRepository = FlightPlanRepository(c)
        self.planning_requests: ports.PlanningRequestRepository = PlanningRequestRepository(c)
        self.user_notifications: ports.UserNotificationRepository = UserNotificationRepository(c)
        self.uss_reports: ports.UssReportRepository = UssReportRepository(c)
        self.airspace_changes: ports.AirspaceChangeRepository = AirspaceChangeRepository(c)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        assert self.conn is not None
        try:
            if exc_type is None:
                for payload in self._notify:
                    self.conn.execute(text("SELECT pg_notify(:c, :p)"), {"c": NOTIFY_CHANNEL, "p": payload})
                for payload in self._events:
                    self.conn.execute(text("SELECT pg_notify(:c, :p)"), {"c": EVENTS_CHANNEL, "p": payload})
                self.conn.commit()
            else:
                self.conn.rollback()
        finally:
            self.conn.close()
            self.conn = None

    def lock(self) -> AirspaceState:
        """Take the airspace lock (idempotent inside the transaction)."""
        if self._locked is None:
            self._locked = self.state.lock()
        return self._locked

    def next_seq(self, new_airspace_id: int | None = None) -> int:
        self.lock()
        if self._seq is None or new_airspace_id is not None:
            self._seq = self.state.bump(new_airspace_id)
        return self._seq

    def schema_revisions(self) -> tuple[str | None, str]:
        """(current, head) Alembic revision of the database schema."""
        from app.adapters.db.migrate import current_revision, head_revision

        assert self.conn is not None
        return current_revision(self.conn), head_revision()

    def notify_decided(self, operation_id: str) -> None:
        """NOTIFY waiting clients at commit that this operation's contract was decided."""
        self._notify.append(operation_id)

    def notify_event(self, owner: str, event_id: int) -> None:
        """NOTIFY the owner's event streams at commit (every API replica LISTENs)."""
        self._events.append(f"{owner} {event_id}")
