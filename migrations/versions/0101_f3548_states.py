"""F3548 lifecycle state of our Accepted operations (Accepted, Activated, Nonconforming, Contingent).

Revision ID: 0101
Revises: 0100
"""

from alembic import op

revision = "0101"
down_revision = "0100"
branch_labels = None
depends_on = None

UPGRADE = """
CREATE TABLE uss_intent_states (
    operation_id uuid PRIMARY KEY REFERENCES operations (id) ON DELETE CASCADE,
    state text NOT NULL CONSTRAINT uss_intent_states_state
        CHECK (state IN ('Accepted', 'Activated', 'Nonconforming', 'Contingent')),
    updated_at timestamptz NOT NULL DEFAULT now()
);
"""


def upgrade() -> None:
    op.execute(UPGRADE)


def downgrade() -> None:
    op.execute("DROP TABLE IF EXISTS uss_intent_states CASCADE")
