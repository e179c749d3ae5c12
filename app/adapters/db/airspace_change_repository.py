"""Airspace-change propagation in PostGIS: which live operations a change meets, the change log, and
changing a constraint in place.

"Meets" is the 4D test on the stored volumes: footprint intersects the change's polygon (WGS84), time
ranges overlap (``&&`` on ``tstzrange``) and altitude bands overlap (open intervals). One statement per
change answers for every Planned, Accepted or Activated operation at once: the volumes' 4D GiST
(footprint, during, kind) narrows the candidates, the join keeps the live states. For an airspace import
the change is every NFZ of the new version (the NFZs' polygon GiST, 0103).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any
from uuid import UUID

import shapely
from sqlalchemy import (
    Connection,
    and_,
    func,
    insert,
    or_,
    select,
    text,
    update,
)

from app.adapters.db import tables as t
from app.adapters.db.airspace_change_tables import airspace_changes
from app.adapters.db.repositories import volume_conditions, volume_record
from app.adapters.db.rows import row_values
from app.services.records.airspace import ConstraintRecord, Extent4D
from app.services.records.operations import VolumeKind, VolumeRecord


class AirspaceChangeRepository:
    def __init__(self, conn: Connection) -> None:
        self.conn = conn

    def volumes_meeting_area(
        self, extent: Extent4D, states: Sequence[str], kinds: Sequence[str]
    ) -> list[tuple[UUID, str, VolumeRecord]]:
        """(operation id, state, volume) for every volume of a live operation meeting ``extent``."""
        v, o = t.volumes, t.operations
        stmt = (
            select(v, o.c.state.label("op_state"))
            .join(o, o.c.id == v.c.operation_id)
            .where(*volume_conditions(extent), v.c.kind.in_(list(kinds)), o.c.state.in_(list(states)))
            .order_by(v.c.operation_id, v.c.kind, v.c.ordinal)
        )
        return [(r.operation_id, r.op_state, volume_record(r)) for r in self.conn.execute(stmt)]

    def volumes_meeting_nfzs(
        self, airspace_id: int, states: Sequence[str], kinds: Sequence[str]
    ) -> list[tuple[UUID, str, str, VolumeRecord]]:
        """(operation id, state, NFZ id, volume) for every volume of a live operation meeting an NFZ of
        the stored airspace ``airspace_id`` in 4D (NFZs without a time window or band are unbounded)."""
        v, o, n = t.volumes, t.operations, t.nfzs
        stmt = (
            select(v, o.c.state.label("op_state"), n.c.nfz_id.label("nfz_id"))
            .join(o, o.c.id == v.c.operation_id)
            .join(n, and_(n.c.airspace_id == airspace_id, func.ST_Intersects(v.c.footprint, n.c.polygon)))
            .where(
                or_(n.c.during.is_(None), v.c.during.op("&&")(n.c.during)),
                or_(n.c.altitude_upper_m.is_(None), v.c.altitude_lower_m < n.c.altitude_upper_m),
                or_(n.c.altitude_lower_m.is_(None), v.c.altitude_upper_m > n.c.altitude_lower_m),
                v.c.kind.in_(list(kinds)),
                o.c.state.in_(list(states)),
            )
            .order_by(v.c.operation_id, v.c.kind, v.c.ordinal)
        )
        return [(r.operation_id, r.op_state, r.nfz_id, volume_record(r)) for r in self.conn.execute(stmt)]

    def volumes_meeting_each(
        self,
        areas: Sequence[tuple[str, float, float, float, float]],
        kinds: Sequence[str],
        exclude_operation: UUID | None = None,
        after_seq: int | None = None,
    ) -> list[tuple[int, VolumeRecord]]:
        """(area index, volume without ellipses) for every stored volume of ``kinds`` meeting one of
        ``areas`` = (WGS84 WKT, time start, time end, altitude lower, upper; POSIX s, metres) in 4D:
        one statement for them all (the commit's candidates for a whole contract), each area joined
        through the volumes' 4D GiST. ``after_seq``: only volumes written after that change."""
        if not areas:
            return []
        params: dict[str, Any] = {"kinds": list(kinds), "exclude": exclude_operation, "after": after_seq}
        rows = []
        for i, (wkt, t0, t1, lo, hi) in enumerate(areas):
            rows.append(
                f"(CAST(:k{i} AS integer), ST_GeomFromText(:w{i}, 4326), "
                f"tstzrange(to_timestamp(:a{i}), to_timestamp(:b{i})), "
                f"CAST(:l{i} AS double precision), CAST(:h{i} AS double precision))"
            )
            params.update({f"k{i}": i, f"w{i}": wkt, f"a{i}": t0, f"b{i}": t1, f"l{i}": lo, f"h{i}": hi})
        stmt = text(
            "SELECT a.k, v.id, v.operation_id, v.kind, v.ordinal, ST_AsBinary(v.footprint) AS wkb, "
            "extract(epoch FROM lower(v.during)) AS t0, extract(epoch FROM upper(v.during)) AS t1, "
            "v.altitude_lower_m, v.altitude_upper_m "
            "FROM (VALUES " + ", ".join(rows) + ") AS a(k, geom, during, lo, hi) "
            "JOIN volumes v ON ST_Intersects(v.footprint, a.geom) AND v.during && a.during "
            "AND v.altitude_lower_m < a.hi AND v.altitude_upper_m > a.lo "
            "WHERE v.kind = ANY(:kinds) "
            "AND (CAST(:exclude AS uuid) IS NULL OR v.operation_id <> CAST(:exclude AS uuid)) "
            "AND (CAST(:after AS bigint) IS NULL OR v.seq > CAST(:after AS bigint)) "
            "ORDER BY a.k, v.id"
        )
        out = []
        for r in self.conn.execute(stmt, params):
            rec = VolumeRecord(
                operation_id=r.operation_id,
                kind=VolumeKind(r.kind),
                ordinal=r.ordinal,
                footprint=shapely.from_wkb(bytes(r.wkb)),
                time_start=float(r.t0),
                time_end=float(r.t1),
                altitude_lower_m=r.altitude_lower_m,
                altitude_upper_m=r.altitude_upper_m,
                id=r.id,
            )
            out.append((int(r.k), rec))
        return out

    def stuck_replans(self, before: float) -> list[tuple[UUID, str]]:
        """(id, why) of Accepted operations whose pending re-plan cannot finish: its job ended without
        deciding it (failed, cancelled, aborted, or succeeded leaving it pending), or it began before
        ``before`` (POSIX s)."""
        rows = self.conn.execute(
            text(
                "SELECT o.id, j.status::text AS status, o.replan_at < to_timestamp(:before) AS late "
                "FROM operations o LEFT JOIN procrastinate_jobs j ON j.id = o.job_id "
                "WHERE o.state = 'Accepted' AND o.replan_cause IS NOT NULL AND ("
                "j.status IN ('failed', 'cancelled', 'aborted', 'succeeded') "
                "OR o.replan_at < to_timestamp(:before))"
            ),
            {"before": before},
        )
        return [
            (
                r.id,
                "re-plan not decided in time"
                if r.late
                else f"re-plan job ended ({r.status}) without a decision",
            )
            for r in rows
        ]

    def log(
        self,
        kind: str,
        affected: list[dict[str, Any]],
        constraint_id: UUID | None = None,
        airspace_version: int | None = None,
    ) -> int:
        """Record one change and what was done to each operation it met; returns the log id."""
        return int(
            self.conn.execute(
                insert(airspace_changes)
                .values(
                    kind=kind,
                    constraint_id=constraint_id,
                    airspace_version=airspace_version,
                    affected=affected,
                )
                .returning(airspace_changes.c.id)
            ).scalar_one()
        )

    def changes(self, constraint_id: UUID | None = None, limit: int = 100) -> list[dict[str, Any]]:
        """The newest logged changes (of one constraint, when given), newest first."""
        c = airspace_changes.c
        stmt = select(airspace_changes).order_by(c.id.desc()).limit(limit)
        if constraint_id is not None:
            stmt = stmt.where(c.constraint_id == constraint_id)
        return [dict(r._mapping) for r in self.conn.execute(stmt)]

    def update_constraint(self, rec: ConstraintRecord) -> bool:
        """Change an active constraint in place (polygon, window, band, name) with ``rec.seq``."""
        values = row_values(rec, t.constraints)
        for fixed in ("id", "owner", "created_at", "deleted_at"):
            values.pop(fixed, None)
        result = self.conn.execute(
            update(t.constraints)
            .where(t.constraints.c.id == rec.id, t.constraints.c.deleted_at.is_(None))
            .values(**values)
        )
        return result.rowcount == 1
