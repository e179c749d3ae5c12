"""InterUSS flight_planning v1: flight plans, idempotent requests, user notifications, USS reports (issue 15).

* ``flight_plans``: the test driver's ``flight_plan_id`` <-> our operation (``operation_id``, kept across
  modifications, which bump the operation's OVN and version), with what the driver last gave and got:
  usage_state, uas_state, execution_style, the planning result and flight_plan_status, and the flight
  plan as planned (``as_planned``, JSON in the interface's own shape). ``owner`` is the token subject.
* ``flight_planning_requests``: the answer to each ``request_id`` (PUT flight_plans, POST
  clear_area_requests), so a repeated request gets the first answer.
* ``user_notifications``: what the virtual user has been shown (GET /user_notifications), by time.
* ``uss_reports``: ``POST /uss/v1/reports`` bodies (F3548 ``ErrorReport``), with the id we assigned.

Revision ID: 0104
Revises: 0103
"""

from alembic import op

revision = "0104"
down_revision = "0103"
branch_labels = None
depends_on = None

UPGRADE = """
CREATE TABLE flight_plans (
    id uuid PRIMARY KEY,
    owner text NOT NULL,
    operation_id uuid UNIQUE REFERENCES operations (id) ON DELETE SET NULL,
    usage_state text NOT NULL CHECK (usage_state IN ('Planned', 'InUse', 'Closed')),
    uas_state text NOT NULL,
    execution_style text NOT NULL CHECK (execution_style IN ('Hypothetical', 'IfAllowed', 'InReality')),
    planning_result text NOT NULL
        CHECK (planning_result IN ('Completed', 'Rejected', 'Failed', 'NotSupported')),
    flight_plan_status text NOT NULL
        CHECK (flight_plan_status IN ('NotPlanned', 'Planned', 'OkToFly', 'OffNominal', 'Closed')),
    priority integer NOT NULL DEFAULT 0,
    as_planned jsonb NOT NULL,
    created_at timestamptz NOT NULL DEFAULT now(),
    updated_at timestamptz NOT NULL DEFAULT now()
);

CREATE TABLE flight_planning_requests (
    request_id text PRIMARY KEY,
    kind text NOT NULL,
    flight_plan_id uuid,
    response jsonb NOT NULL,
    created_at timestamptz NOT NULL DEFAULT now()
);

CREATE TABLE user_notifications (
    id bigserial PRIMARY KEY,
    owner text NOT NULL,
    flight_plan_id uuid,
    observed_at timestamptz NOT NULL DEFAULT now(),
    message text NOT NULL,
    conflicts text NOT NULL DEFAULT 'Unknown' CHECK (conflicts IN ('Unknown', 'None', 'Single', 'Multiple'))
);
CREATE INDEX user_notifications_time_idx ON user_notifications (observed_at);

CREATE TABLE uss_reports (
    report_id text PRIMARY KEY,
    reporter text NOT NULL,
    report jsonb NOT NULL,
    received_at timestamptz NOT NULL DEFAULT now()
);
"""

DOWNGRADE = """
DROP TABLE IF EXISTS uss_reports;
DROP TABLE IF EXISTS user_notifications;
DROP TABLE IF EXISTS flight_planning_requests;
DROP TABLE IF EXISTS flight_plans;
"""


def upgrade() -> None:
    op.execute(UPGRADE)


def downgrade() -> None:
    op.execute(DOWNGRADE)
