"""SQLAlchemy Core table of airspace-change propagation, mirroring migration 0103 (shared metadata).

``airspace_changes``: one row per constraint created, changed or deleted and per airspace import, with
the operations the change met and the action taken for each. The route-version and re-plan columns of
``operations`` are read and written by :mod:`app.adapters.db.airspace_change_repository`.
"""

from __future__ import annotations

from sqlalchemy import Column, Index, Integer, Text, text
from sqlalchemy.dialects.postgresql import JSONB, UUID

from app.adapters.db.tables import now_column, serial_table

airspace_changes = serial_table(
    "airspace_changes",
    Column("kind", Text, nullable=False),
    Column("constraint_id", UUID(as_uuid=True)),
    Column("airspace_version", Integer),
    Column("affected", JSONB, nullable=False, server_default=text("'[]'::jsonb")),
    now_column("created_at"),
    Index("airspace_changes_constraint_idx", "constraint_id", "id"),
)
