"""Airspace changes after acceptance: route versions, change propagation (issue 14).

Revision ID: 0103
Revises: 0102
"""

from alembic import op  # noqa: F401 (used once the revision has content)

revision = "0103"
down_revision = "0102"
branch_labels = None
depends_on = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass
