"""Flight conformance: full operation lifecycle states, telemetry, conformance, operator events (issue 12).

* ``operations.state`` carries the whole life: Planned, Accepted, Activated, Nonconforming, Contingent,
  Ended, Rejected, Cancelled (a CHECK). The F3548 sub-state that 0101 kept beside it in
  ``uss_intent_states`` is folded in: existing rows move into ``operations.state`` and the table goes.
* The operation keeps its contract's promise (``flight_model``) and its conformance book-keeping:
  activation and end times, the last report time, when continuous non-conformance began and why.
* ``volumes.kind`` gains ``off_nominal`` (F3548 off-nominal volumes of Nonconforming / Contingent
  operations): in the same 4D GiST as everything the planner avoids.
* ``telemetry``: append-only position reports. The primary key (operation_id, time) is the btree for
  "reports of one operation after t" and makes a retried batch idempotent (ON CONFLICT DO NOTHING);
  a GiST on the position serves spatial queries. No foreign key to ``operations``: its per-row trigger
  was 40 % of a 100-report insert, and the ingest holds the operation's row lock when it inserts
  (operations are never deleted; TRUNCATE ... CASCADE lists the table).
* ``operator_events``: the operator's event stream; ``id`` (bigserial) is the SSE ``Last-Event-ID``;
  (owner, id) serves "my events after id", (operation_id, id) an operation's history.

Revision ID: 0102
Revises: 0101
"""

from alembic import op

revision = "0102"
down_revision = "0101"
branch_labels = None
depends_on = None

STATES = ("Planned", "Accepted", "Activated", "Nonconforming", "Contingent", "Ended", "Rejected", "Cancelled")
STATE_LIST = ", ".join(f"'{s}'" for s in STATES)

UPGRADE = f"""
UPDATE operations o SET state = s.state
  FROM uss_intent_states s
 WHERE s.operation_id = o.id AND o.state = 'Accepted' AND s.state <> 'Accepted';
DROP TABLE uss_intent_states;

ALTER TABLE operations
    ADD CONSTRAINT operations_state CHECK (state IN ({STATE_LIST})),
    ADD COLUMN flight_model jsonb,
    ADD COLUMN activated_at timestamptz,
    ADD COLUMN ended_at timestamptz,
    ADD COLUMN last_report_at timestamptz,
    ADD COLUMN nonconforming_since timestamptz,
    ADD COLUMN conformance_reason text;
-- No index on last_report_at: every telemetry batch moves it, and an indexed column would stop those
-- updates from being HOT (each would write every index of operations). The janitor's gap check
-- reads the few operations in flight through operations_state_idx.

ALTER TABLE volumes DROP CONSTRAINT volumes_kind;
ALTER TABLE volumes ADD CONSTRAINT volumes_kind CHECK (kind IN ('contract', 'reservation', 'off_nominal'));

CREATE TABLE telemetry (
    operation_id uuid NOT NULL,  -- no FK: ingest locks the operation row first; operations are never deleted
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
);
CREATE INDEX telemetry_position_gist ON telemetry USING gist (position);

CREATE TABLE operator_events (
    id bigserial PRIMARY KEY,
    owner text NOT NULL,
    operation_id uuid REFERENCES operations (id) ON DELETE CASCADE,
    kind text NOT NULL,
    payload jsonb NOT NULL DEFAULT '{{}}'::jsonb,
    time timestamptz NOT NULL DEFAULT now()
);
CREATE INDEX operator_events_owner_idx ON operator_events (owner, id);
CREATE INDEX operator_events_operation_idx ON operator_events (operation_id, id);
"""

DOWNGRADE = """
DROP TABLE IF EXISTS operator_events;
DROP TABLE IF EXISTS telemetry;
DELETE FROM volumes WHERE kind = 'off_nominal';
ALTER TABLE volumes DROP CONSTRAINT volumes_kind;
ALTER TABLE volumes ADD CONSTRAINT volumes_kind CHECK (kind IN ('contract', 'reservation'));
CREATE TABLE uss_intent_states (
    operation_id uuid PRIMARY KEY REFERENCES operations (id) ON DELETE CASCADE,
    state text NOT NULL CONSTRAINT uss_intent_states_state
        CHECK (state IN ('Accepted', 'Activated', 'Nonconforming', 'Contingent')),
    updated_at timestamptz NOT NULL DEFAULT now()
);
INSERT INTO uss_intent_states (operation_id, state)
    SELECT id, state FROM operations WHERE state IN ('Activated', 'Nonconforming', 'Contingent');
UPDATE operations SET state = 'Accepted' WHERE state IN ('Activated', 'Nonconforming', 'Contingent');
UPDATE operations SET state = 'Cancelled' WHERE state = 'Ended';
ALTER TABLE operations
    DROP CONSTRAINT operations_state,
    DROP COLUMN flight_model,
    DROP COLUMN activated_at,
    DROP COLUMN ended_at,
    DROP COLUMN last_report_at,
    DROP COLUMN nonconforming_since,
    DROP COLUMN conformance_reason;
"""


def upgrade() -> None:
    op.execute(UPGRADE)


def downgrade() -> None:
    op.execute(DOWNGRADE)
