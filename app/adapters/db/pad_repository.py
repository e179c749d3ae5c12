"""Pad slots in PostgreSQL (table ``pad_slots``, migration 0106). Times POSIX s <-> ``[)`` tstzrange."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any
from uuid import UUID

from sqlalchemy import Row, and_, delete, insert, select, update

from app.adapters.db import tables as t
from app.adapters.db.convert import in_uuids, range_bounds, trange
from app.adapters.db.keyed import Repository
from app.adapters.db.pad_tables import pad_slots
from app.domain.pads import PadSlot
from app.services.records.pads import BookedSlot, SlotKind


def _slot(row: Row) -> PadSlot:
    start, end = range_bounds(row.during)
    return PadSlot(
        row.vertiport_id,
        int(row.pad),
        float(start or 0.0),
        float(end or 0.0),
        row.movement,
        str(row.operation_id),
    )


def _values(operation_id: UUID, s: PadSlot, kind: SlotKind, seq: int) -> dict[str, Any]:
    return {
        "operation_id": operation_id,
        "vertiport_id": s.vertiport_id,
        "pad": s.pad,
        "movement": s.movement,
        "kind": kind.value,
        "during": trange(s.start, s.end),
        "seq": seq,
    }


class PadSlotRepository(Repository):
    def replace(self, operation_id: UUID, slots: Sequence[PadSlot], kind: SlotKind, seq: int) -> None:
        """Delete the operation's slots of ``kind`` and store these instead (the exclusion constraint
        refuses one that overlaps another operation's slot on the same pad)."""
        c = pad_slots.c
        self.conn.execute(delete(pad_slots).where(c.operation_id == operation_id, c.kind == kind.value))
        if slots:
            self.conn.execute(insert(pad_slots), [_values(operation_id, s, kind, seq) for s in slots])

    def promote(self, operation_id: UUID, seq: int) -> None:
        """The reservation's slots become the contract's (the old contract's slots are freed)."""
        c = pad_slots.c
        self.conn.execute(
            delete(pad_slots).where(c.operation_id == operation_id, c.kind == SlotKind.CONTRACT.value)
        )
        self.conn.execute(
            update(pad_slots)
            .where(c.operation_id == operation_id)
            .values(kind=SlotKind.CONTRACT.value, seq=seq)
        )

    def delete_for(self, operation_id: UUID) -> None:
        self.conn.execute(delete(pad_slots).where(pad_slots.c.operation_id == operation_id))

    def of(self, operation_id: UUID, kind: SlotKind | None = None) -> list[PadSlot]:
        c = pad_slots.c
        q = select(pad_slots).where(c.operation_id == operation_id).order_by(c.id)
        if kind is not None:
            q = q.where(c.kind == kind.value)
        return [_slot(r) for r in self.conn.execute(q)]

    def for_operations(self, operation_ids: Iterable[UUID]) -> dict[UUID, list[PadSlot]]:
        ids = list(operation_ids)
        out: dict[UUID, list[PadSlot]] = {i: [] for i in ids}
        if not ids:
            return out
        c = pad_slots.c
        for r in self.conn.execute(select(pad_slots).where(in_uuids(c.operation_id, ids)).order_by(c.id)):
            out[r.operation_id].append(_slot(r))
        return out

    def between(self, vertiport_id: str, time_start: float, time_end: float) -> list[BookedSlot]:
        """The slots at the vertiport overlapping [time_start, time_end), with their operation's owner."""
        c, o = pad_slots.c, t.operations.c
        q = (
            select(pad_slots, o.owner)
            .join(t.operations, o.id == c.operation_id)
            .where(c.vertiport_id == vertiport_id, c.during.op("&&")(trange(time_start, time_end)))
            .order_by(c.during, c.pad)
        )
        return [BookedSlot(_slot(r), SlotKind(r.kind), r.owner) for r in self.conn.execute(q)]

    def clashes(self, operation_id: UUID) -> list[PadSlot]:
        """Slots of other operations on the same pad as one of ``operation_id``'s, overlapping it (the
        exclusion constraint makes this empty; the contract commit asks anyway)."""
        mine, other = pad_slots.alias("mine"), pad_slots.alias("other")
        q = (
            select(other)
            .join(
                mine,
                and_(
                    mine.c.vertiport_id == other.c.vertiport_id,
                    mine.c.pad == other.c.pad,
                    mine.c.during.op("&&")(other.c.during),
                    mine.c.operation_id != other.c.operation_id,
                ),
            )
            .where(mine.c.operation_id == operation_id)
        )
        return [_slot(r) for r in self.conn.execute(q)]

    def at_vertiport(self, vertiport_id: str) -> list[tuple[int, PadSlot]]:
        """(row id, slot) of every slot at the vertiport, by start time."""
        c = pad_slots.c
        q = select(pad_slots).where(c.vertiport_id == vertiport_id).order_by(c.during, c.id)
        return [(int(r.id), _slot(r)) for r in self.conn.execute(q)]

    def vertiports(self) -> list[str]:
        """The vertiports with at least one slot booked."""
        return list(self.conn.execute(select(pad_slots.c.vertiport_id).distinct()).scalars())

    def move(self, slot_id: int, pad: int, seq: int) -> None:
        """Move one slot to another pad of its vertiport."""
        self.conn.execute(update(pad_slots).where(pad_slots.c.id == slot_id).values(pad=pad, seq=seq))
