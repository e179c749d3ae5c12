"""SQLAlchemy Core tables of flight conformance, mirroring migration 0102 (on the shared metadata).

``telemetry``: append-only position reports, primary key (operation_id, time); ``operator_events``:
the operators' event streams; both partitioned by time (migration 0105). Positions WGS84 lon/lat
(SRID 4326), altitudes metres W84.
"""

from __future__ import annotations

from sqlalchemy import Boolean, Column, DateTime, Float, ForeignKey, Index, Table, Text, text
from sqlalchemy.dialects.postgresql import JSONB, UUID

from app.adapters.db.tables import metadata, now_column, partitioned_serial_table, wgs84

telemetry = Table(
    "telemetry",
    metadata,
    Column("operation_id", UUID(as_uuid=True), primary_key=True),  # no FK (migration 0102)
    Column("time", DateTime(timezone=True), primary_key=True),
    Column("position", wgs84("POINT"), nullable=False),
    Column("altitude_m", Float, nullable=False),
    Column("ground_speed_mps", Float),
    Column("track_deg", Float),
    Column("accuracy_h_m", Float),
    Column("accuracy_v_m", Float),
    Column("conforming", Boolean, nullable=False),
    now_column("received_at"),
    Index("telemetry_position_gist", "position", postgresql_using="gist"),
    postgresql_partition_by="RANGE (time)",  # migration 0105
)

operator_events = partitioned_serial_table(
    "operator_events",
    "time",
    Column("owner", Text, nullable=False),
    Column("operation_id", UUID(as_uuid=True), ForeignKey("operations.id", ondelete="CASCADE")),
    Column("kind", Text, nullable=False),
    Column("payload", JSONB, nullable=False, server_default=text("'{}'::jsonb")),
    Index("operator_events_owner_idx", "owner", "id"),
    Index("operator_events_operation_idx", "operation_id", "id"),
)
