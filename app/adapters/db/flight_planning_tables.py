"""SQLAlchemy Core tables of the flight_planning v1 interface and F3548 USS reports (migration 0104)."""

from __future__ import annotations

from sqlalchemy import Column, ForeignKey, Index, Integer, Table, Text, text
from sqlalchemy.dialects.postgresql import JSONB, UUID

from app.adapters.db.tables import created_updated, metadata, now_column, serial_table, uuid_table

#: The test driver's flight plans and the operation each one is (``operation_id`` survives modifications).
flight_plans = uuid_table(
    "flight_plans",
    Column("owner", Text, nullable=False),
    Column("operation_id", UUID(as_uuid=True), ForeignKey("operations.id", ondelete="SET NULL"), unique=True),
    Column("usage_state", Text, nullable=False),
    Column("uas_state", Text, nullable=False),
    Column("execution_style", Text, nullable=False),
    Column("planning_result", Text, nullable=False),
    Column("flight_plan_status", Text, nullable=False),
    Column("priority", Integer, nullable=False, server_default=text("0")),
    Column("as_planned", JSONB, nullable=False),
    *created_updated(),
)

#: The first answer to each request_id (a repeated request gets it again).
flight_planning_requests = Table(
    "flight_planning_requests",
    metadata,
    Column("request_id", Text, primary_key=True),
    Column("kind", Text, nullable=False),
    Column("flight_plan_id", UUID(as_uuid=True)),
    Column("response", JSONB, nullable=False),
    now_column("created_at"),
)

#: What the virtual user was shown, by time (GET /flight_planning/v1/user_notifications).
user_notifications = serial_table(
    "user_notifications",
    Column("owner", Text, nullable=False),
    Column("flight_plan_id", UUID(as_uuid=True)),
    now_column("observed_at"),
    Column("message", Text, nullable=False),
    Column("conflicts", Text, nullable=False, server_default=text("'Unknown'")),
    Index("user_notifications_time_idx", "observed_at"),
)

#: F3548 ``ErrorReport`` bodies received on POST /uss/v1/reports, under the id we assigned.
uss_reports = Table(
    "uss_reports",
    metadata,
    Column("report_id", Text, primary_key=True),
    Column("reporter", Text, nullable=False),
    Column("report", JSONB, nullable=False),
    now_column("received_at"),
)
