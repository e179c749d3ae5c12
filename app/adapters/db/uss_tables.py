"""SQLAlchemy Core tables of the USS-to-USS side, mirroring migration 0100 (on the shared metadata)."""

from __future__ import annotations

from sqlalchemy import (
    BigInteger,
    Boolean,
    Column,
    DateTime,
    Index,
    Integer,
    Text,
    text,
)
from sqlalchemy.dialects.postgresql import JSONB, TSTZRANGE, UUID

from app.adapters.db.tables import (
    altitude_band,
    created_updated,
    now_column,
    partitioned_serial_table,
    uuid_table,
    wgs84,
)

foreign_intents = uuid_table(
    "foreign_intents",
    Column("manager", Text, nullable=False),
    Column("uss_base_url", Text, nullable=False),
    Column("ovn", Text, nullable=False),
    Column("version", Integer, nullable=False),
    Column("state", Text, nullable=False),
    Column("priority", Integer, nullable=False, server_default=text("0")),
    Column("during", TSTZRANGE, nullable=False),
    Column("extent", wgs84("POLYGON"), nullable=False),
    Column("volumes", JSONB, nullable=False),
    now_column("received_at"),
    now_column("updated_at"),
    Column("deleted_at", DateTime(timezone=True)),
    Column("seq", BigInteger, nullable=False),
    Index("foreign_intents_seq_idx", "seq"),
    Index("foreign_intents_4d_gist", "extent", "during", postgresql_using="gist"),
)

uss_subscriptions = uuid_table(
    "uss_subscriptions",
    Column("owner", Text, nullable=False),
    Column("uss_base_url", Text, nullable=False),
    Column("extents", JSONB, nullable=False),
    Column("area", wgs84("POLYGON"), nullable=False),
    Column("during", TSTZRANGE, nullable=False),
    *altitude_band(),
    Column("notify_for_operational_intents", Boolean, nullable=False, server_default=text("true")),
    Column("notification_index", Integer, nullable=False, server_default=text("0")),
    Column("version", Integer, nullable=False, server_default=text("1")),
    *created_updated(),
    Index("uss_subscriptions_4d_gist", "area", "during", postgresql_using="gist"),
)

uss_outbox = partitioned_serial_table(  # partitioned by created_at (migration 0105)
    "uss_outbox",
    "created_at",
    Column("subscription_id", UUID(as_uuid=True)),
    Column("peer_base_url", Text, nullable=False),
    Column("operational_intent_id", UUID(as_uuid=True), nullable=False),
    Column("payload", JSONB, nullable=False),
    Column("attempts", Integer, nullable=False, server_default=text("0")),
    now_column("next_attempt_at"),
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
