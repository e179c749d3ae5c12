"""Repositories of the flight_planning v1 interface (flight plans, request answers, user notifications)
and of F3548 USS reports (tables of migration 0104)."""

from __future__ import annotations

from typing import Any
from uuid import UUID

from sqlalchemy import Connection, Row, delete, select
from sqlalchemy.dialects.postgresql import insert as pg_insert

from app.adapters.db.convert import from_dt, to_dt
from app.adapters.db.flight_planning_tables import flight_planning_requests as req
from app.adapters.db.flight_planning_tables import flight_plans as fpl
from app.adapters.db.flight_planning_tables import user_notifications as un
from app.adapters.db.flight_planning_tables import uss_reports as rep
from app.adapters.db.keyed import get_row, upsert_row
from app.services.flight_planning_model import FlightPlanRecord, UserNotificationRecord


class FlightPlanRepository:
    def __init__(self, conn: Connection) -> None:
        self.conn = conn

    def get(self, flight_plan_id: UUID, for_update: bool = False) -> FlightPlanRecord | None:
        row = get_row(self.conn, fpl, flight_plan_id, for_update)
        return None if row is None else _plan(row)

    def save(self, rec: FlightPlanRecord) -> None:
        values = {
            "id": rec.id,
            "owner": rec.owner,
            "operation_id": rec.operation_id,
            "usage_state": rec.usage_state,
            "uas_state": rec.uas_state,
            "execution_style": rec.execution_style,
            "planning_result": rec.planning_result,
            "flight_plan_status": rec.flight_plan_status,
            "priority": rec.priority,
            "as_planned": rec.as_planned,
        }
        upsert_row(self.conn, fpl, values)

    def delete(self, flight_plan_id: UUID) -> bool:
        return self.conn.execute(delete(fpl).where(fpl.c.id == flight_plan_id)).rowcount == 1

    def with_operations(self, operation_ids: list[UUID]) -> list[FlightPlanRecord]:
        if not operation_ids:
            return []
        rows = self.conn.execute(select(fpl).where(fpl.c.operation_id.in_(operation_ids)))
        return [_plan(r) for r in rows]


def _plan(row: Row[Any]) -> FlightPlanRecord:
    m = row._mapping
    return FlightPlanRecord(
        id=m["id"],
        owner=m["owner"],
        operation_id=m["operation_id"],
        usage_state=m["usage_state"],
        uas_state=m["uas_state"],
        execution_style=m["execution_style"],
        planning_result=m["planning_result"],
        flight_plan_status=m["flight_plan_status"],
        priority=int(m["priority"]),
        as_planned=dict(m["as_planned"]),
        created_at=from_dt(m["created_at"]) or 0.0,
        updated_at=from_dt(m["updated_at"]) or 0.0,
    )


class PlanningRequestRepository:
    """The first answer to each ``request_id``."""

    def __init__(self, conn: Connection) -> None:
        self.conn = conn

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


class UserNotificationRepository:
    def __init__(self, conn: Connection) -> None:
        self.conn = conn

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


class UssReportRepository:
    def __init__(self, conn: Connection) -> None:
        self.conn = conn

    def add(self, report_id: str, reporter: str, report: dict[str, Any]) -> None:
        self.conn.execute(pg_insert(rep).values(report_id=report_id, reporter=reporter, report=report))

    def get(self, report_id: str) -> tuple[str, dict[str, Any]] | None:
        row = self.conn.execute(select(rep).where(rep.c.report_id == report_id)).one_or_none()
        return None if row is None else (row.reporter, dict(row.report))
