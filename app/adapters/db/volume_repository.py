"""The volumes repository (table ``volumes``, range-partitioned by ``ends_at``, migration 0105) and the
4D query conditions other repositories share."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any
from uuid import UUID

import shapely
from sqlalchemy import (
    ColumnElement,
    Float,
    Row,
    Select,
    Text,
    and_,
    delete,
    func,
    insert,
    literal,
    literal_column,
    select,
    type_coerce,
    update,
)

from app.adapters.db import tables as t
from app.adapters.db.convert import in_uuids, meets, to_dt
from app.adapters.db.keyed import Repository
from app.adapters.db.rows import record, row_values
from app.services.records.airspace import Extent4D
from app.services.records.operations import VolumeKind, VolumeQuery, VolumeRecord


def volume_conditions(extent: Extent4D) -> list[ColumnElement[bool]]:
    """A stored volume meets ``extent``: footprint intersects its area, time ranges and altitude bands
    overlap (an open side of the band is unbounded), in the form the GiST index serves; and it ends
    after the extent starts (``ends_at``, the partition key: the partitions that ended before are
    not read)."""
    v = t.volumes.c
    conds = list(meets(v.footprint, v.during, extent.area, extent.time_start, extent.time_end))
    if extent.time_start > 0:
        conds.append(v.ends_at > to_dt(extent.time_start))
    if extent.altitude_upper_m is not None:
        conds.append(v.altitude_lower_m < literal(float(extent.altitude_upper_m), Float))
    if extent.altitude_lower_m is not None:
        conds.append(v.altitude_upper_m > literal(float(extent.altitude_lower_m), Float))
    return conds


def query_4d_statement(query: VolumeQuery, exclude_operation: UUID | None = None) -> Select:
    """The 4D query: volumes of the query's kinds meeting its extent (:func:`volume_conditions`)."""
    conds = [*volume_conditions(query.extent), t.volumes.c.kind.in_([k.value for k in query.kinds])]
    if exclude_operation is not None:
        conds.append(t.volumes.c.operation_id != exclude_operation)
    return select(t.volumes).where(and_(*conds)).order_by(t.volumes.c.id).limit(query.limit)


class VolumeRepository(Repository):
    """Volumes (table ``volumes``, partitioned by ``ends_at``). Writes keep the operation's
    ``ends_at``, the end of its last nominal volume (contract or reservation), which the janitor's
    expiry query reads (:meth:`OperationRepository.past_end`)."""

    def prepare(self, volumes: Sequence[VolumeRecord]) -> PreparedVolumes:
        """The rows of ``volumes`` for :meth:`replace`, converted now (footprints to WKT, times to
        ranges): a contract commit prepares them before it takes the airspace lock."""
        return PreparedVolumes(len(volumes), [_volume_values(v, 0) for v in volumes])

    def replace(
        self,
        operation_id: UUID,
        volumes: Sequence[VolumeRecord],
        seq: int,
        prepared: object | None = None,
    ) -> None:
        """Delete the operation's volumes and store these instead (``prepared``: their rows from
        :meth:`prepare`)."""
        self.conn.execute(delete(t.volumes).where(t.volumes.c.operation_id == operation_id))
        if volumes:
            if isinstance(prepared, PreparedVolumes) and prepared.count == len(volumes):
                rows = [{**r, "seq": seq} for r in prepared.rows]
            else:
                rows = [_volume_values(v, seq) for v in volumes]
            self.conn.execute(insert(t.volumes), rows)
        self._set_end(operation_id)

    def _set_end(self, operation_id: UUID) -> None:
        """``operations.ends_at`` = the end of the operation's last stored nominal volume (kept when it
        has none any more: the operation ended, its row keeps when it did)."""
        v = t.volumes.c
        last = (
            select(func.max(v.ends_at))
            .where(v.operation_id == operation_id, v.kind != VolumeKind.OFF_NOMINAL.value)
            .scalar_subquery()
        )
        self.conn.execute(
            update(t.operations)
            .where(t.operations.c.id == operation_id)
            .values(ends_at=func.coalesce(last, t.operations.c.ends_at))
        )

    def add_many(self, volumes: Sequence[VolumeRecord], seq: int) -> None:
        """Insert volumes of many operations in one statement (bulk loads: the benchmark); the
        operations' ``ends_at`` is the caller's."""
        if volumes:
            self.conn.execute(insert(t.volumes), [_volume_values(v, seq) for v in volumes])

    def replace_kind(
        self, operation_id: UUID, kind: VolumeKind, volumes: Sequence[VolumeRecord], seq: int
    ) -> None:
        """Delete the operation's volumes of one kind and store these (all of that kind) instead."""
        assert all(v.kind is kind for v in volumes)
        self.conn.execute(
            delete(t.volumes).where(t.volumes.c.operation_id == operation_id, t.volumes.c.kind == kind.value)
        )
        if volumes:
            self.conn.execute(insert(t.volumes), [_volume_values(v, seq) for v in volumes])
        if kind is not VolumeKind.OFF_NOMINAL:
            self._set_end(operation_id)

    def delete_for(self, operation_id: UUID) -> None:
        self.conn.execute(delete(t.volumes).where(t.volumes.c.operation_id == operation_id))

    def for_operations(
        self, operation_ids: Iterable[UUID], ending_after: float | None = None, middle_ellipse: bool = False
    ) -> dict[UUID, list[VolumeRecord]]:
        """The operations' volumes by operation; ``ending_after`` (POSIX s): only those that end after
        it (the partitions that ended before are not read). ``middle_ellipse``: of each volume's
        ellipses only the one sampled nearest the middle of its window, the one an occupancy obstacle
        keeps (:func:`app.domain.occupancy.obstacles_from_contract`: the same one, ties to the first),
        picked in the database instead of parsing ten or more per volume in Python."""
        ids = list(operation_ids)
        out: dict[UUID, list[VolumeRecord]] = {i: [] for i in ids}
        if not ids:
            return out
        v = t.volumes.c
        skipped = ("during", "footprint", "ellipses") if middle_ellipse else ("during", "footprint")
        # the time range's bounds as epoch seconds (parsing tens of thousands of range texts is slow)
        q = select(
            *(c for c in t.volumes.c if c.name not in skipped),
            type_coerce(v.footprint, Text).label("footprint"),  # hex EWKB, parsed in one call below
            func.extract("epoch", func.lower(v.during)).label("start_s"),
            func.extract("epoch", func.upper(v.during)).label("end_s"),
            *([MIDDLE_ELLIPSE] if middle_ellipse else []),
        ).where(in_uuids(v.operation_id, ids))
        if ending_after is not None:
            q = q.where(v.ends_at > to_dt(ending_after))
        for rec in volume_records(self.conn.execute(q.order_by(v.ordinal)).all()):
            out[rec.operation_id].append(rec)
        return out

    def of(self, operation_id: UUID, kind: VolumeKind | None = None) -> list[VolumeRecord]:
        q = select(t.volumes).where(t.volumes.c.operation_id == operation_id).order_by(t.volumes.c.ordinal)
        if kind is not None:
            q = q.where(t.volumes.c.kind == kind.value)
        return volume_records(self.conn.execute(q).all())

    def query_4d(self, query: VolumeQuery, exclude_operation: UUID | None = None) -> list[VolumeRecord]:
        """The volumes the 4D query (:func:`query_4d_statement`) finds, in id order."""
        q = query_4d_statement(query, exclude_operation)
        return volume_records(self.conn.execute(q).all())

    query_4d_statement = staticmethod(query_4d_statement)  # (the statement itself, for EXPLAIN)


@dataclass(frozen=True)
class PreparedVolumes:
    """Volume rows converted ahead of their write, without the change sequence (set at the write)."""

    count: int
    rows: list[dict[str, Any]]


def _volume_values(v: VolumeRecord, seq: int) -> dict[str, Any]:
    values = row_values(v, t.volumes, seq=seq, ends_at=to_dt(v.time_end))
    values.pop("id", None)  # the database numbers them
    return values


def volume_record(row: Row) -> VolumeRecord:
    return record(VolumeRecord, row, ellipses=list(row.ellipses or []))


def _wkb(data: Any) -> bytes | str:
    """WKB as the driver gives it (hex text or bytes), for :func:`shapely.from_wkb`."""
    return data if isinstance(data, str | bytes) else bytes(data)


# the ellipse nearest the middle of the volume's window, as a one-element array (NULL: none); the same
# float8 arithmetic as Python's 0.5 * (start + end) and abs(t - mid) on the same epoch seconds, and the
# first in the array on a tie, as Python's min()
MIDDLE_ELLIPSE: ColumnElement[Any] = literal_column(
    "(SELECT jsonb_agg(m.e) FROM (SELECT a.e FROM jsonb_array_elements(volumes.ellipses)"
    " WITH ORDINALITY AS a(e, k) ORDER BY abs((a.e->>'t')::float8"
    " - 0.5 * (extract(epoch from lower(volumes.during))::float8"
    " + extract(epoch from upper(volumes.during))::float8)), a.k LIMIT 1) AS m)"
).label("ellipses")


def volume_records(rows: Sequence[Row]) -> list[VolumeRecord]:
    """:func:`volume_record` of many rows of ``volumes`` at once: the footprints parsed in one vectorised
    WKB call, the fields read directly (a start-up rebuild reads tens of thousands)."""
    if not rows:
        return []
    footprints = shapely.from_wkb([_wkb(getattr(r.footprint, "data", r.footprint)) for r in rows])
    epochs = "start_s" in rows[0]._fields  # (for_operations reads the bounds as epoch seconds)
    return [
        VolumeRecord(
            operation_id=r.operation_id,
            kind=VolumeKind(r.kind),
            ordinal=r.ordinal,
            footprint=g,
            time_start=float(r.start_s) if epochs else r.during.lower.timestamp(),
            time_end=float(r.end_s) if epochs else r.during.upper.timestamp(),
            altitude_lower_m=r.altitude_lower_m,
            altitude_upper_m=r.altitude_upper_m,
            ellipses=list(r.ellipses or []),
            id=r.id,
        )
        for r, g in zip(rows, footprints, strict=True)
    ]
