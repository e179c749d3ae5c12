"""Storage partitioned by time, with retention; operations' end time for expiry (issue 23).

* ``volumes``, ``telemetry``, ``operator_events`` and ``uss_outbox`` become range-partitioned tables
  (PostgreSQL declarative partitioning), daily, on a time column: ``volumes.ends_at`` (new: the upper
  end of ``during``, set by the repository), ``telemetry.time``, ``operator_events.time`` and
  ``uss_outbox.created_at``. Each gets a DEFAULT partition and daily partitions covering the rows it
  holds and the days ahead (volumes: the F3548 plan horizon, 30 days, plus one; the others two days);
  the janitor makes the later ones and drops those past the retention
  (:mod:`app.adapters.db.partitions`). The existing rows move into the new tables.
* A partitioned table's primary key must hold the partition key: ``volumes`` (id, ends_at),
  ``operator_events`` (id, time), ``uss_outbox`` (id, created_at); ``telemetry`` keeps
  (operation_id, time). The ids keep their sequences. Foreign keys from ``volumes`` and
  ``operator_events`` to ``operations`` stay (no table references any of the four).
* Indexes are declared on the parent, so every partition has them, the 4D GiST of volumes included,
  named ``<index>_<partition suffix>``.
* ``operations.ends_at``: the end of the operation's last nominal volume (contract or reservation),
  kept by the volume repository; a partial index on the live states serves the janitor's one query
  "live operations past their end".

Revision ID: 0105
Revises: 0104
"""

import time

from alembic import op
from sqlalchemy import text

from app.adapters.db.partitions import create_partition

revision = "0105"
down_revision = "0104"
branch_labels = None
depends_on = None

DAY = 86400
AHEAD_DAYS = {"volumes": 31, "telemetry": 2, "operator_events": 2, "uss_outbox": 2}

RENAME_OLD = """
ALTER TABLE volumes RENAME TO volumes_old;
ALTER INDEX volumes_pkey RENAME TO volumes_old_pkey;
ALTER INDEX volumes_4d_gist RENAME TO volumes_old_4d_gist;
ALTER INDEX volumes_operation_idx RENAME TO volumes_old_operation_idx;
ALTER SEQUENCE volumes_id_seq OWNED BY NONE;
ALTER TABLE telemetry RENAME TO telemetry_old;
ALTER INDEX telemetry_pkey RENAME TO telemetry_old_pkey;
ALTER INDEX telemetry_position_gist RENAME TO telemetry_old_position_gist;
ALTER TABLE operator_events RENAME TO operator_events_old;
ALTER INDEX operator_events_pkey RENAME TO operator_events_old_pkey;
ALTER INDEX operator_events_owner_idx RENAME TO operator_events_old_owner_idx;
ALTER INDEX operator_events_operation_idx RENAME TO operator_events_old_operation_idx;
ALTER SEQUENCE operator_events_id_seq OWNED BY NONE;
ALTER TABLE uss_outbox RENAME TO uss_outbox_old;
ALTER INDEX uss_outbox_pkey RENAME TO uss_outbox_old_pkey;
ALTER INDEX uss_outbox_pending_idx RENAME TO uss_outbox_old_pending_idx;
ALTER INDEX uss_outbox_order_idx RENAME TO uss_outbox_old_order_idx;
ALTER SEQUENCE uss_outbox_id_seq OWNED BY NONE;
"""

CREATE_NEW = """
CREATE TABLE volumes (
    id bigint NOT NULL DEFAULT nextval('volumes_id_seq'),
    operation_id uuid NOT NULL REFERENCES operations (id) ON DELETE CASCADE,
    kind text NOT NULL CONSTRAINT volumes_kind CHECK (kind IN ('contract', 'reservation', 'off_nominal')),
    ordinal integer NOT NULL,
    footprint geometry(Polygon, 4326) NOT NULL,
    during tstzrange NOT NULL,
    altitude_lower_m double precision NOT NULL,
    altitude_upper_m double precision NOT NULL,
    ellipses jsonb NOT NULL DEFAULT '[]'::jsonb,
    seq bigint NOT NULL,
    ends_at timestamptz NOT NULL,
    CONSTRAINT volumes_altitudes CHECK (altitude_lower_m < altitude_upper_m),
    CONSTRAINT volumes_ends_at CHECK (ends_at = upper(during)),
    PRIMARY KEY (id, ends_at)
) PARTITION BY RANGE (ends_at);
ALTER SEQUENCE volumes_id_seq OWNED BY volumes.id;
CREATE INDEX volumes_4d_gist ON volumes USING gist (footprint, during, kind);
CREATE INDEX volumes_operation_idx ON volumes (operation_id);

CREATE TABLE telemetry (
    operation_id uuid NOT NULL,
    time timestamptz NOT NULL,
    position geometry(Point, 4326) NOT NULL,
    altitude_m double precision NOT NULL,
    ground_speed_mps double precision,
    track_deg double precision,
    accuracy_h_m double precision,
    accuracy_v_m double precision,
    conforming boolean NOT NULL,
    received_at timestamptz NOT NULL DEFAULT now(),
    PRIMARY KEY (operation_id, time)
) PARTITION BY RANGE (time);
CREATE INDEX telemetry_position_gist ON telemetry USING gist (position);

CREATE TABLE operator_events (
    id bigint NOT NULL DEFAULT nextval('operator_events_id_seq'),
    owner text NOT NULL,
    operation_id uuid REFERENCES operations (id) ON DELETE CASCADE,
    kind text NOT NULL,
    payload jsonb NOT NULL DEFAULT '{}'::jsonb,
    time timestamptz NOT NULL DEFAULT now(),
    PRIMARY KEY (id, time)
) PARTITION BY RANGE (time);
ALTER SEQUENCE operator_events_id_seq OWNED BY operator_events.id;
CREATE INDEX operator_events_owner_idx ON operator_events (owner, id);
CREATE INDEX operator_events_operation_idx ON operator_events (operation_id, id);

CREATE TABLE uss_outbox (
    id bigint NOT NULL DEFAULT nextval('uss_outbox_id_seq'),
    subscription_id uuid,
    peer_base_url text NOT NULL,
    operational_intent_id uuid NOT NULL,
    payload jsonb NOT NULL,
    created_at timestamptz NOT NULL DEFAULT now(),
    attempts integer NOT NULL DEFAULT 0,
    next_attempt_at timestamptz NOT NULL DEFAULT now(),
    delivered_at timestamptz,
    failed_at timestamptz,
    last_status integer,
    last_error text,
    PRIMARY KEY (id, created_at)
) PARTITION BY RANGE (created_at);
ALTER SEQUENCE uss_outbox_id_seq OWNED BY uss_outbox.id;
CREATE INDEX uss_outbox_pending_idx ON uss_outbox (next_attempt_at)
    WHERE delivered_at IS NULL AND failed_at IS NULL;
CREATE INDEX uss_outbox_order_idx ON uss_outbox (peer_base_url, operational_intent_id, id)
    WHERE delivered_at IS NULL AND failed_at IS NULL;

CREATE TABLE volumes_default PARTITION OF volumes DEFAULT;
CREATE TABLE telemetry_default PARTITION OF telemetry DEFAULT;
CREATE TABLE operator_events_default PARTITION OF operator_events DEFAULT;
CREATE TABLE uss_outbox_default PARTITION OF uss_outbox DEFAULT;
"""

OLD_KEY = {
    "volumes": "upper(during)",
    "telemetry": "time",
    "operator_events": "time",
    "uss_outbox": "created_at",
}

MOVE = """
INSERT INTO volumes (id, operation_id, kind, ordinal, footprint, during, altitude_lower_m, altitude_upper_m,
                     ellipses, seq, ends_at)
    SELECT id, operation_id, kind, ordinal, footprint, during, altitude_lower_m, altitude_upper_m,
           ellipses, seq, upper(during) FROM volumes_old;
INSERT INTO telemetry SELECT * FROM telemetry_old;
INSERT INTO operator_events SELECT * FROM operator_events_old;
INSERT INTO uss_outbox SELECT * FROM uss_outbox_old;
DROP TABLE volumes_old, telemetry_old, operator_events_old, uss_outbox_old;

ALTER TABLE operations ADD COLUMN ends_at timestamptz;
UPDATE operations o SET ends_at = v.ends_at
  FROM (SELECT operation_id, max(ends_at) AS ends_at FROM volumes WHERE kind <> 'off_nominal'
         GROUP BY operation_id) v
 WHERE v.operation_id = o.id;
CREATE INDEX operations_ending_idx ON operations (ends_at)
    WHERE state IN ('Planned', 'Accepted', 'Activated', 'Nonconforming', 'Contingent');
ANALYZE volumes;
ANALYZE telemetry;
ANALYZE operator_events;
ANALYZE uss_outbox;
"""


def _partition_days(bind, table: str) -> list[int]:  # type: ignore[no-untyped-def]
    """Day numbers (since the epoch, UTC) with rows in the old table, and yesterday .. the days ahead."""
    today = int(time.time() // DAY)
    days = set(range(today - 1, today + AHEAD_DAYS[table] + 1))
    stored = bind.execute(
        text(f"SELECT DISTINCT floor(extract(epoch FROM {OLD_KEY[table]}) / {DAY}) FROM {table}_old")
    ).scalars()
    days.update(int(d) for d in stored if d is not None)
    return sorted(days)


def upgrade() -> None:
    bind = op.get_bind()
    op.execute(RENAME_OLD)
    op.execute(CREATE_NEW)
    for table in OLD_KEY:
        for day in _partition_days(bind, table):
            create_partition(bind, table, float(day * DAY), float((day + 1) * DAY), DAY)
    op.execute(MOVE)


DOWNGRADE = """
DROP INDEX IF EXISTS operations_ending_idx;
ALTER TABLE operations DROP COLUMN IF EXISTS ends_at;
CREATE TABLE volumes_plain (LIKE volumes INCLUDING DEFAULTS INCLUDING CONSTRAINTS);
INSERT INTO volumes_plain SELECT * FROM volumes;
CREATE TABLE telemetry_plain (LIKE telemetry INCLUDING DEFAULTS);
INSERT INTO telemetry_plain SELECT * FROM telemetry;
CREATE TABLE operator_events_plain (LIKE operator_events INCLUDING DEFAULTS);
INSERT INTO operator_events_plain SELECT * FROM operator_events;
CREATE TABLE uss_outbox_plain (LIKE uss_outbox INCLUDING DEFAULTS);
INSERT INTO uss_outbox_plain SELECT * FROM uss_outbox;
ALTER SEQUENCE volumes_id_seq OWNED BY NONE;
ALTER SEQUENCE operator_events_id_seq OWNED BY NONE;
ALTER SEQUENCE uss_outbox_id_seq OWNED BY NONE;
DROP TABLE volumes, telemetry, operator_events, uss_outbox;
ALTER TABLE volumes_plain RENAME TO volumes;
ALTER TABLE volumes DROP CONSTRAINT volumes_ends_at, DROP COLUMN ends_at;
ALTER TABLE volumes ADD PRIMARY KEY (id),
    ADD FOREIGN KEY (operation_id) REFERENCES operations (id) ON DELETE CASCADE;
ALTER SEQUENCE volumes_id_seq OWNED BY volumes.id;
CREATE INDEX volumes_4d_gist ON volumes USING gist (footprint, during, kind);
CREATE INDEX volumes_operation_idx ON volumes (operation_id);
ALTER TABLE telemetry_plain RENAME TO telemetry;
ALTER TABLE telemetry ADD PRIMARY KEY (operation_id, time);
CREATE INDEX telemetry_position_gist ON telemetry USING gist (position);
ALTER TABLE operator_events_plain RENAME TO operator_events;
ALTER TABLE operator_events ADD PRIMARY KEY (id),
    ADD FOREIGN KEY (operation_id) REFERENCES operations (id) ON DELETE CASCADE;
ALTER SEQUENCE operator_events_id_seq OWNED BY operator_events.id;
CREATE INDEX operator_events_owner_idx ON operator_events (owner, id);
CREATE INDEX operator_events_operation_idx ON operator_events (operation_id, id);
ALTER TABLE uss_outbox_plain RENAME TO uss_outbox;
ALTER TABLE uss_outbox ADD PRIMARY KEY (id);
ALTER SEQUENCE uss_outbox_id_seq OWNED BY uss_outbox.id;
CREATE INDEX uss_outbox_pending_idx ON uss_outbox (next_attempt_at)
    WHERE delivered_at IS NULL AND failed_at IS NULL;
CREATE INDEX uss_outbox_order_idx ON uss_outbox (peer_base_url, operational_intent_id, id)
    WHERE delivered_at IS NULL AND failed_at IS NULL;
"""


def downgrade() -> None:
    op.execute(DOWNGRADE)
