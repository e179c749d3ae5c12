"""Flight conformance: full operation lifecycle states, telemetry, conformance, operator events (issue 12).

Revision ID: 0102
Revises: 0101
"""

from alembic import op  # noqa: F401 (used once the revision has content)

revision = "0102"
down_revision = "0101"
branch_labels = None
depends_on = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass
