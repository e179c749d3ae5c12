"""SQLAlchemy Core tables of the USS-to-USS side, mirroring migration 0100 (on the shared metadata)."""

from __future__ import annotations

from geoalchemy2 import Geometry
from sqlalchemy import (
    BigInteger,
    Boolean,
    Column,
    DateTime,
    Float,
    Index,
    Integer,
    Table,
    Text,
    text,
)
from sqlalchemy.dialects.postgresql import JSONB, TSTZRANGE, UUID

from app.adapters.db.tables import metadata

foreign_intents = Table(
    "foreign_intents",
    metadata,
    Column("id", UUID(as_uuid=True), primary_key=True),
    Column("manager", Text, nullable=False),
    Column("uss_base_url", Text, nullable=False),
    Column("ovn", Text, nullable=False),
    Column("version", Integer, nullable=False),
    Column("state", Text, nullable=False),
    Column("priority", Integer, nullable=False, server_default=text("0")),
    Column("during", TSTZRANGE, nullable=False),
    Column("extent", Geometry("POLYGON", srid=4326, spatial_index=False), nullable=False),
    Column("volumes", JSONB, nullable=False),
    Column("received_at", DateTime(timezone=True), nullable=False, server_default=text("now()")),
    Column("updated_at", DateTime(timezone=True), nullable=False, server_default=text("now()")),
    Column("deleted_at", DateTime(timezone=True)),
    Column("seq", BigInteger, nullable=False),
    Index("foreign_intents_seq_idx", "seq"),
    Index("foreign_intents_4d_gist", "extent", "during", postgresql_using="gist"),
)

uss_subscriptions = Table(
    "uss_subscriptions",
    metadata,
    Column("id", UUID(as_uuid=True), primary_key=True),
    Column("owner", Text, nullable=False),
    Column("uss_base_url", Text, nullable=False),
    Column("extents", JSONB, nullable=False),
    Column("area", Geometry("POLYGON", srid=4326, spatial_index=False), nullable=False),
    Column("during", TSTZRANGE, nullable=False),
    Column("altitude_lower_m", Float, nullable=False),
    Column("altitude_upper_m", Float, nullable=False),
    Column("notify_for_operational_intents", Boolean, nullable=False, server_default=text("true")),
    Column("notification_index", Integer, nullable=False, server_default=text("0")),
    Column("version", Integer, nullable=False, server_default=text("1")),
    Column("created_at", DateTime(timezone=True), nullable=False, server_default=text("now()")),
    Column("updated_at", DateTime(timezone=True), nullable=False, server_default=text("now()")),
    Index("uss_subscriptions_4d_gist", "area", "during", postgresql_using="gist"),
)

uss_outbox = Table(
    "uss_outbox",
    metadata,
    Column("id", BigInteger, primary_key=True, autoincrement=True),
    Column("subscription_id", UUID(as_uuid=True)),
    Column("peer_base_url", Text, nullable=False),
    Column("operational_intent_id", UUID(as_uuid=True), nullable=False),
    Column("payload", JSONB, nullable=False),
    Column("created_at", DateTime(timezone=True), nullable=False, server_default=text("now()")),
    Column("attempts", Integer, nullable=False, server_default=text("0")),
    Column("next_attempt_at", DateTime(timezone=True), nullable=False, server_default=text("now()")),
    Column("delivered_at", DateTime(timezone=True)),
    Column("failed_at", DateTime(timezone=True)),
    Column("last_status", Integer),
    Column("last_error", Text),
    Index(
        "uss_outbox_pending_idx",
        "next_attempt_at",
        postgresql_where=text("delivered_at IS NULL AND failed_at IS NULL"),
    ),
    Index(
        "uss_outbox_order_idx",
        "peer_base_url",
        "operational_intent_id",
        "id",
        postgresql_where=text("delivered_at IS NULL AND failed_at IS NULL"),
    ),
)
