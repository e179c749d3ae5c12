"""InterUSS flight_planning v1: flight plans, USS reports (issue 15).

Revision ID: 0104
Revises: 0103
"""

from alembic import op  # noqa: F401 (used once the revision has content)

revision = "0104"
down_revision = "0103"
branch_labels = None
depends_on = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass
