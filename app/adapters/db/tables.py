"""SQLAlchemy Core tables (GeoAlchemy2 geometry), mirroring the Alembic migrations.

Geometry is WGS84 lon/lat (SRID 4326); times are ``timestamptz`` / ``tstzrange``; altitudes are metres
(W84). The migrations in ``migrations/versions`` are the schema's truth; these tables are how the code
addresses it (a test compares the two).
"""

from __future__ import annotations

from geoalchemy2 import Geometry
from sqlalchemy import (
    BigInteger,
    Boolean,
    CheckConstraint,
    Column,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    SmallInteger,
    Table,
    Text,
    text,
)
from sqlalchemy.dialects.postgresql import JSONB, TSTZRANGE, UUID
from sqlalchemy.schema import SchemaItem

metadata = MetaData()


def wgs84(kind: str) -> Geometry:
    """A WGS84 lon/lat geometry type (SRID 4326) of ``kind`` (POINT, POLYGON, ...); the GiST indexes
    are declared on the tables, so none is implied."""
    return Geometry(kind, srid=4326, spatial_index=False)


def now_column(name: str) -> Column:
    """A ``timestamptz NOT NULL DEFAULT now()`` column: set by the database's clock."""
    return Column(name, DateTime(timezone=True), nullable=False, server_default=text("now()"))


def created_updated() -> tuple[Column, Column]:
    """``created_at`` and ``updated_at`` (``timestamptz NOT NULL DEFAULT now()``)."""
    return now_column("created_at"), now_column("updated_at")


def altitude_band(nullable: bool = False) -> tuple[Column, Column]:
    """``altitude_lower_m`` and ``altitude_upper_m`` (metres W84), NULL allowed when ``nullable``."""
    return (
        Column("altitude_lower_m", Float, nullable=nullable),
        Column("altitude_upper_m", Float, nullable=nullable),
    )


def uuid_table(name: str, *items: SchemaItem) -> Table:
    """A table on the shared metadata keyed by a UUID ``id`` that the service assigns."""
    return Table(name, metadata, Column("id", UUID(as_uuid=True), primary_key=True), *items)


def serial_table(name: str, *items: SchemaItem) -> Table:
    """A table on the shared metadata keyed by a ``bigserial`` ``id`` that the database assigns."""
    return Table(name, metadata, Column("id", BigInteger, primary_key=True, autoincrement=True), *items)


def partitioned_serial_table(name: str, key: str, *items: SchemaItem) -> Table:
    """A table range-partitioned by the ``timestamptz`` column ``key`` (migration 0105), keyed by
    (``id`` from a sequence, ``key``): a partitioned table's primary key holds its partition key."""
    return Table(
        name,
        metadata,
        Column("id", BigInteger, primary_key=True, autoincrement=True),
        Column(key, DateTime(timezone=True), primary_key=True, nullable=False, server_default=text("now()")),
        *items,
        postgresql_partition_by=f"RANGE ({key})",
    )


#: One row (id = 1): the airspace lock (``SELECT ... FOR UPDATE``) and the change sequence. Every
#: change that planning must see (operations, volumes, constraints) is written under this row lock and
#: stamps its rows with ``seq + 1``, so sequence numbers grow in commit order.
airspace_state = Table(
    "airspace_state",
    metadata,
    Column("id", SmallInteger, primary_key=True),
    Column("seq", BigInteger, nullable=False, server_default=text("0")),
    Column("airspace_version", Integer, nullable=False, server_default=text("0")),
    Column("airspace_id", Integer, ForeignKey("airspaces.id"), nullable=True),
    now_column("updated_at"),
    CheckConstraint("id = 1", name="airspace_state_singleton"),
)

airspaces = Table(
    "airspaces",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("name", Text, nullable=False),
    Column("description", Text, nullable=False, server_default=text("''")),
    Column("scenario", JSONB, nullable=False),
    Column("clearance_m", Float, nullable=False),
    Column("bounds", wgs84("POLYGON"), nullable=False),
    now_column("imported_at"),
)

nfzs = Table(
    "nfzs",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("airspace_id", Integer, ForeignKey("airspaces.id", ondelete="CASCADE"), nullable=False),
    Column("nfz_id", Text, nullable=False),
    Column("name", Text, nullable=False),
    Column("polygon", wgs84("POLYGON"), nullable=False),
    *altitude_band(nullable=True),
    Column("during", TSTZRANGE),
)

vertiports = Table(
    "vertiports",
    metadata,
    Column("airspace_id", Integer, ForeignKey("airspaces.id", ondelete="CASCADE"), primary_key=True),
    Column("vertiport_id", Text, primary_key=True),
    Column("name", Text, nullable=False),
    Column("location", wgs84("POINT"), nullable=False),
)

#: Temporary NFZs with a time window. Deleting one keeps the row (``deleted_at``) and bumps ``seq``
#: so that every process notices.
constraints = uuid_table(
    "constraints",
    Column("name", Text, nullable=False),
    Column("owner", Text, nullable=False),
    Column("polygon", wgs84("POLYGON"), nullable=False),
    *altitude_band(nullable=True),
    Column("during", TSTZRANGE, nullable=False),
    now_column("created_at"),
    Column("deleted_at", DateTime(timezone=True)),
    Column("seq", BigInteger, nullable=False),
)

operations = uuid_table(
    "operations",
    Column("owner", Text, nullable=False),
    Column("state", Text, nullable=False),
    Column("ovn", Text, nullable=False),
    Column("version", Integer, nullable=False, server_default=text("1")),
    Column("priority", Integer, nullable=False, server_default=text("0")),
    Column("intent", JSONB, nullable=False),
    Column("origin_ref", Text),
    Column("destination_ref", Text),
    Column("origin", wgs84("POINT"), nullable=False),
    Column("destination", wgs84("POINT"), nullable=False),
    Column("earliest_departure", DateTime(timezone=True), nullable=False),
    Column("latest_departure", DateTime(timezone=True), nullable=False),
    Column("cruise_speed_mps", Float, nullable=False),
    Column("aircraft_type", Text, nullable=False),
    *altitude_band(),
    Column("monte_carlo", JSONB, nullable=False),
    Column("route", wgs84("LINESTRING")),
    Column("route_times", JSONB),
    Column("departure", DateTime(timezone=True)),
    Column("arrival", DateTime(timezone=True)),
    Column("length_m", Float),
    Column("job_id", BigInteger),
    Column("job_stage", Text),
    Column("job_progress", Integer, nullable=False, server_default=text("0")),
    Column("replans", Integer, nullable=False, server_default=text("0")),
    Column("rejection_reason", Text),
    *created_updated(),
    Column("decided_at", DateTime(timezone=True)),
    Column("deadline_at", DateTime(timezone=True), nullable=False),
    Column("seq", BigInteger, nullable=False),
    # flight conformance (migration 0102): the contract's promise and the monitor's book-keeping
    Column("flight_model", JSONB),
    Column("activated_at", DateTime(timezone=True)),
    Column("ended_at", DateTime(timezone=True)),
    Column("last_report_at", DateTime(timezone=True)),
    Column("nonconforming_since", DateTime(timezone=True)),
    Column("conformance_reason", Text),
    # airspace changes and modifications (migration 0103): route versions, a pending re-plan, a flag
    Column("route_version", Integer, nullable=False, server_default=text("1")),
    Column("contract_route_version", Integer),
    Column("route_stale", Boolean, nullable=False, server_default=text("false")),
    Column("replan_cause", Text),
    Column("replan_constraint_id", UUID(as_uuid=True)),
    Column("replan_reason", Text),
    Column("replan_at", DateTime(timezone=True)),
    Column("replan_previous", JSONB),
    Column("flagged_reason", Text),
    Column("flagged_at", DateTime(timezone=True)),
    Column("flagged_constraint_id", UUID(as_uuid=True)),
    # retention (migration 0105): the end of the last nominal volume, for the janitor's expiry query
    Column("ends_at", DateTime(timezone=True)),
    Index("operations_seq_idx", "seq"),
    Index("operations_state_idx", "state"),
    Index("operations_job_idx", "job_id"),
    Index(
        "operations_ending_idx",
        "ends_at",
        postgresql_where=text("state IN ('Planned', 'Accepted', 'Activated', 'Nonconforming', 'Contingent')"),
    ),
)

#: Published OVs (kind ``contract``), provisional corridors (kind ``reservation``) and off-nominal
#: volumes; partitioned by ``ends_at`` (= upper(during), migration 0105), daily.
volumes = Table(
    "volumes",
    metadata,
    Column("id", BigInteger, primary_key=True, autoincrement=True),
    Column(
        "operation_id", UUID(as_uuid=True), ForeignKey("operations.id", ondelete="CASCADE"), nullable=False
    ),
    Column("kind", Text, nullable=False),
    Column("ordinal", Integer, nullable=False),
    Column("footprint", wgs84("POLYGON"), nullable=False),
    Column("during", TSTZRANGE, nullable=False),
    *altitude_band(),
    Column("ellipses", JSONB, nullable=False, server_default=text("'[]'::jsonb")),
    Column("seq", BigInteger, nullable=False),
    Column("ends_at", DateTime(timezone=True), primary_key=True, nullable=False),
    CheckConstraint("kind IN ('contract', 'reservation', 'off_nominal')", name="volumes_kind"),
    CheckConstraint("altitude_lower_m < altitude_upper_m", name="volumes_altitudes"),
    CheckConstraint("ends_at = upper(during)", name="volumes_ends_at"),
    Index("volumes_4d_gist", "footprint", "during", "kind", postgresql_using="gist"),
    Index("volumes_operation_idx", "operation_id"),
    postgresql_partition_by="RANGE (ends_at)",
)
