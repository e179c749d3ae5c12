"""USS interoperability (ASTM F3548-21): foreign intents, peer subscriptions, the notification outbox.

Revision ID: 0100
Revises: 0003
"""

from alembic import op

revision = "0100"
down_revision = "0003"
branch_labels = None
depends_on = None

UPGRADE = """
-- Other USSs' operational intents, known from their notifications: obstacles for our planner.
-- Changes are stamped with airspace_state.seq (under the airspace lock) like our own operations.
CREATE TABLE foreign_intents (
    id uuid PRIMARY KEY,
    manager text NOT NULL,
    uss_base_url text NOT NULL,
    ovn text NOT NULL,
    version integer NOT NULL,
    state text NOT NULL,
    priority integer NOT NULL DEFAULT 0,
    during tstzrange NOT NULL,
    extent geometry(Polygon, 4326) NOT NULL,
    volumes jsonb NOT NULL,
    received_at timestamptz NOT NULL DEFAULT now(),
    updated_at timestamptz NOT NULL DEFAULT now(),
    deleted_at timestamptz,
    seq bigint NOT NULL
);
CREATE INDEX foreign_intents_seq_idx ON foreign_intents (seq);
CREATE INDEX foreign_intents_4d_gist ON foreign_intents USING gist (extent, during);

-- Areas of interest registered by peer USSs (PUT /subscriptions/{id}).
CREATE TABLE uss_subscriptions (
    id uuid PRIMARY KEY,
    owner text NOT NULL,
    uss_base_url text NOT NULL,
    extents jsonb NOT NULL,
    area geometry(Polygon, 4326) NOT NULL,
    during tstzrange NOT NULL,
    altitude_lower_m double precision NOT NULL,
    altitude_upper_m double precision NOT NULL,
    notify_for_operational_intents boolean NOT NULL DEFAULT true,
    notification_index integer NOT NULL DEFAULT 0,
    version integer NOT NULL DEFAULT 1,
    created_at timestamptz NOT NULL DEFAULT now(),
    updated_at timestamptz NOT NULL DEFAULT now()
);
CREATE INDEX uss_subscriptions_4d_gist ON uss_subscriptions USING gist (area, during);

-- Notifications to deliver, written in the same transaction as the change that causes them.
CREATE TABLE uss_outbox (
    id bigserial PRIMARY KEY,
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
    last_error text
);
CREATE INDEX uss_outbox_pending_idx ON uss_outbox (next_attempt_at)
    WHERE delivered_at IS NULL AND failed_at IS NULL;
CREATE INDEX uss_outbox_order_idx ON uss_outbox (peer_base_url, operational_intent_id, id)
    WHERE delivered_at IS NULL AND failed_at IS NULL;
"""


def upgrade() -> None:
    op.execute(UPGRADE)


def downgrade() -> None:
    for table in ("uss_outbox", "uss_subscriptions", "foreign_intents"):
        op.execute(f"DROP TABLE IF EXISTS {table} CASCADE")
