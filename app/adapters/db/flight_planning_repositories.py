"""Repositories of the flight_planning v1 interface (flight plans, request answers, user notifications)
and of F3548 USS reports (tables of migration 0104)."""

from __future__ import annotations

from typing import Any
from uuid import UUID

from sqlalchemy import Row, delete, select
from sqlalchemy.dialects.postgresql import insert as pg_insert

from app.adapters.db.convert import from_dt, to_dt
from app.adapters.db.flight_planning_tables import flight_planning_requests as req
from app.adapters.db.flight_planning_tables import flight_plans as fpl
from app.adapters.db.flight_planning_tables import user_notifications as un
from app.adapters.db.flight_planning_tables import uss_reports as rep
from app.adapters.db.keyed import KeyedRepository, Repository, upsert_row
from app.adapters.db.rows import record, row_values
from app.services.records.flight_planning import FlightPlanRecord, UserNotificationRecord


class FlightPlanRepository(KeyedRepository[FlightPlanRecord]):
    table = fpl

    def to_record(self, row: Row[Any]) -> FlightPlanRecord:
        return record(FlightPlanRecord, row)

    def save(self, rec: FlightPlanRecord) -> None:
        values = row_values(rec, fpl)
        del values["created_at"], values["updated_at"]  # the database's clock
        upsert_row(self.conn, fpl, values)

    def delete(self, flight_plan_id: UUID) -> bool:
        return self.conn.execute(delete(fpl).where(fpl.c.id == flight_plan_id)).rowcount == 1

    def with_operations(self, operation_ids: list[UUID]) -> list[FlightPlanRecord]:
        if not operation_ids:
            return []
        rows = self.conn.execute(select(fpl).where(fpl.c.operation_id.in_(operation_ids)))
        return [self.to_record(r) for r in rows]


class PlanningRequestRepository(Repository):
    """The first answer to each ``request_id``."""

    def get(self, request_id: str) -> tuple[str, UUID | None, dict[str, Any]] | None:
        """(kind, flight_plan_id, response) of an earlier request with this id, or None."""
        row = self.conn.execute(select(req).where(req.c.request_id == request_id)).one_or_none()
        if row is None:
            return None
        return row.kind, row.flight_plan_id, dict(row.response)

    def add(self, request_id: str, kind: str, flight_plan_id: UUID | None, response: dict[str, Any]) -> bool:
        """Store the answer; False when another transaction stored one for this id first."""
        stmt = (
            pg_insert(req)
            .values(request_id=request_id, kind=kind, flight_plan_id=flight_plan_id, response=response)
            .on_conflict_do_nothing(index_elements=[req.c.request_id])
        )
        return self.conn.execute(stmt).rowcount == 1


class UserNotificationRepository(Repository):
    def add(self, owner: str, rec: UserNotificationRecord) -> None:
        self.conn.execute(
            pg_insert(un).values(
                owner=owner,
                flight_plan_id=rec.flight_plan_id,
                observed_at=to_dt(rec.observed_at),
                message=rec.message,
                conflicts=rec.conflicts,
            )
        )

    def between(
        self, owner: str | None, t0: float, t1: float, limit: int = 10_000
    ) -> list[UserNotificationRecord]:
        """Notifications observed in [t0, t1] (of ``owner``, or everyone's when None), oldest first."""
        q = select(un).where(un.c.observed_at >= to_dt(t0), un.c.observed_at <= to_dt(t1))
        if owner is not None:
            q = q.where(un.c.owner == owner)
        rows = self.conn.execute(q.order_by(un.c.observed_at, un.c.id).limit(limit))
        return [
            UserNotificationRecord(
                observed_at=from_dt(r.observed_at) or 0.0,
                message=r.message,
                conflicts=r.conflicts,
                flight_plan_id=r.flight_plan_id,
            )
            for r in rows
        ]


class UssReportRepository(Repository):
    def add(self, report_id: str, reporter: str, report: dict[str, Any]) -> None:
        self.conn.execute(pg_insert(rep).values(report_id=report_id, reporter=reporter, report=report))

    def get(self, report_id: str) -> tuple[str, dict[str, Any]] | None:
        row = self.conn.execute(select(rep).where(rep.c.report_id == report_id)).one_or_none()
        return None if row is None else (row.reporter, dict(row.report))
