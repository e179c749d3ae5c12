"""SQLAlchemy Core table of vertiport pad slots, mirroring migration 0106 (shared metadata).

``pad_slots``: an operation holds pad ``pad`` of ``vertiport_id`` over ``during`` (``[)`` tstzrange) for
a take-off or landing; the migration's exclusion constraint ``pad_slots_no_double_booking`` refuses two
operations on one pad over overlapping ranges.
"""

from __future__ import annotations

from sqlalchemy import BigInteger, CheckConstraint, Column, ForeignKey, Index, Integer, Text
from sqlalchemy.dialects.postgresql import TSTZRANGE, UUID

from app.adapters.db.tables import serial_table

pad_slots = serial_table(
    "pad_slots",
    Column(
        "operation_id", UUID(as_uuid=True), ForeignKey("operations.id", ondelete="CASCADE"), nullable=False
    ),
    Column("vertiport_id", Text, nullable=False),
    Column("pad", Integer, nullable=False),
    Column("movement", Text, nullable=False),
    Column("kind", Text, nullable=False),
    Column("during", TSTZRANGE, nullable=False),
    Column("seq", BigInteger, nullable=False),
    CheckConstraint("pad >= 1", name="pad_slots_pad_check"),
    CheckConstraint("movement IN ('departure', 'arrival')", name="pad_slots_movement_check"),
    CheckConstraint("kind IN ('reservation', 'contract')", name="pad_slots_kind_check"),
    Index("pad_slots_operation_idx", "operation_id"),
)
