"""Repositories of the USS-to-USS side: foreign intents, peer subscriptions, the notification outbox."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any
from uuid import UUID

from shapely.geometry import Polygon
from sqlalchemy import Engine, Row, and_, delete, func, insert, select, text, update

from app.adapters.db.convert import meets, to_dt
from app.adapters.db.keyed import KeyedRepository, Repository, upsert_row
from app.adapters.db.rows import record, row_values
from app.adapters.db.uss_tables import foreign_intents as fi
from app.adapters.db.uss_tables import uss_outbox as ob
from app.adapters.db.uss_tables import uss_subscriptions as sub
from app.adapters.notifier import OutboxItem
from app.services.records.operations import ForeignIntentRecord, SubscriptionRecord, VolumeRecord


class ForeignIntentRepository(KeyedRepository[ForeignIntentRecord]):
    table = fi

    def to_record(self, row: Row) -> ForeignIntentRecord:
        return record(
            ForeignIntentRecord, row, volumes=list(row.volumes or []), deleted=row.deleted_at is not None
        )

    def upsert(self, rec: ForeignIntentRecord, seq: int) -> None:
        upsert_row(self.conn, fi, row_values(rec, fi, seq=seq, deleted_at=None))

    def mark_deleted(self, intent_id: UUID, seq: int) -> bool:
        result = self.conn.execute(
            update(fi)
            .where(fi.c.id == intent_id, fi.c.deleted_at.is_(None))
            .values(deleted_at=func.now(), updated_at=func.now(), seq=seq)
        )
        return result.rowcount == 1

    def live(self) -> list[ForeignIntentRecord]:
        rows = self.conn.execute(select(fi).where(fi.c.deleted_at.is_(None)).order_by(fi.c.id))
        return [self.to_record(r) for r in rows]

    def changed_since(self, seq: int) -> list[ForeignIntentRecord]:
        return [self.to_record(r) for r in self.conn.execute(select(fi).where(fi.c.seq > seq))]

    def overlapping(self, area: Polygon, time_start: float, time_end: float) -> list[ForeignIntentRecord]:
        """Live foreign intents whose extent meets ``area`` (WGS84) during [time_start, time_end)."""
        rows = self.conn.execute(
            select(fi).where(
                fi.c.deleted_at.is_(None), *meets(fi.c.extent, fi.c.during, area, time_start, time_end)
            )
        )
        return [self.to_record(r) for r in rows]


class SubscriptionRepository(KeyedRepository[SubscriptionRecord]):
    table = sub

    def to_record(self, row: Row) -> SubscriptionRecord:
        return record(SubscriptionRecord, row, extents=dict(row.extents))

    def save(self, rec: SubscriptionRecord) -> None:
        upsert_row(self.conn, sub, row_values(rec, sub))

    def delete(self, subscription_id: UUID) -> None:
        self.conn.execute(delete(sub).where(sub.c.id == subscription_id))

    def matching(self, volumes: Sequence[VolumeRecord]) -> list[SubscriptionRecord]:
        """Subscriptions (for operational intents) whose 4D area meets any of these volumes (WGS84, s,
        m), in one query (one row of ``unnest`` a volume, each served by the (area, during) GiST index)."""
        if not volumes:
            return []
        hits = text(
            "SELECT DISTINCT s.id FROM uss_subscriptions s JOIN unnest(CAST(:wkt AS text[]), "
            "CAST(:t0 AS timestamptz[]), CAST(:t1 AS timestamptz[]), CAST(:lo AS float8[]), "
            "CAST(:hi AS float8[])) AS v(wkt, t0, t1, lo, hi) "
            "ON s.notify_for_operational_intents "
            "AND ST_Intersects(s.area, ST_GeomFromText(v.wkt, 4326)) "
            "AND s.during && tstzrange(v.t0, v.t1, '[)') "
            "AND s.altitude_lower_m < v.hi AND s.altitude_upper_m > v.lo"
        ).bindparams(
            wkt=[v.footprint.wkt for v in volumes],
            t0=[to_dt(v.time_start) for v in volumes],
            t1=[to_dt(v.time_end) for v in volumes],
            lo=[float(v.altitude_lower_m) for v in volumes],
            hi=[float(v.altitude_upper_m) for v in volumes],
        )
        rows = self.conn.execute(select(sub).where(sub.c.id.in_(hits)).order_by(sub.c.id))
        return [self.to_record(r) for r in rows]

    def next_notification_index(self, subscription_id: UUID) -> int:
        return int(
            self.conn.execute(
                update(sub)
                .where(sub.c.id == subscription_id)
                .values(notification_index=sub.c.notification_index + 1)
                .returning(sub.c.notification_index)
            ).scalar_one()
        )


class OutboxWriter(Repository):
    """Adds notifications to the outbox inside the caller's transaction."""

    def add(
        self, subscription_id: UUID | None, peer_base_url: str, intent_id: UUID, payload: dict[str, Any]
    ) -> None:
        self.conn.execute(
            insert(ob).values(
                subscription_id=subscription_id,
                peer_base_url=peer_base_url,
                operational_intent_id=intent_id,
                payload=payload,
            )
        )


class OutboxStore:
    """The delivery side of the outbox (implements :class:`app.adapters.notifier.Outbox`).

    Each call is its own short transaction. ``claim_due`` leases rows by pushing ``next_attempt_at``
    ahead (``FOR UPDATE SKIP LOCKED``, so several workers share the work), and only the oldest pending
    notification of each (peer, intent) is due, so a peer receives one intent's changes in order.
    """

    def __init__(self, engine: Engine) -> None:
        self.engine = engine

    def claim_due(self, limit: int, lease_s: float) -> list[OutboxItem]:
        older = ob.alias("older")
        pending = and_(ob.c.delivered_at.is_(None), ob.c.failed_at.is_(None))
        first_of_its_intent = ~(
            select(older.c.id)
            .where(
                older.c.peer_base_url == ob.c.peer_base_url,
                older.c.operational_intent_id == ob.c.operational_intent_id,
                older.c.id < ob.c.id,
                older.c.delivered_at.is_(None),
                older.c.failed_at.is_(None),
            )
            .exists()
        )
        due = (
            select(ob.c.id)
            .where(pending, ob.c.next_attempt_at <= func.now(), first_of_its_intent)
            .order_by(ob.c.id)
            .limit(limit)
            .with_for_update(skip_locked=True)
        )
        with self.engine.begin() as conn:
            rows = conn.execute(
                update(ob)
                .where(ob.c.id.in_(due.scalar_subquery()))
                .values(next_attempt_at=func.now() + text(f"interval '{float(lease_s)} seconds'"))
                .returning(ob.c.id, ob.c.peer_base_url, ob.c.payload, ob.c.attempts, ob.c.created_at)
            ).all()
        return [
            OutboxItem(r.id, r.peer_base_url, dict(r.payload), r.attempts, r.created_at.timestamp())
            for r in sorted(rows)
        ]

    def mark_delivered(self, item_id: int, status: int | None) -> None:
        with self.engine.begin() as conn:
            conn.execute(
                update(ob)
                .where(ob.c.id == item_id)
                .values(
                    delivered_at=func.now(), attempts=ob.c.attempts + 1, last_status=status, last_error=None
                )
            )

    def mark_retry(self, item_id: int, attempts: int, delay_s: float, error: str | None) -> None:
        with self.engine.begin() as conn:
            conn.execute(
                update(ob)
                .where(ob.c.id == item_id)
                .values(
                    attempts=attempts,
                    next_attempt_at=to_dt_now_plus(delay_s),
                    last_error=(error or "")[:1000],
                )
            )

    def mark_failed(self, item_id: int, attempts: int, error: str | None) -> None:
        with self.engine.begin() as conn:
            conn.execute(
                update(ob)
                .where(ob.c.id == item_id)
                .values(attempts=attempts, failed_at=func.now(), last_error=(error or "")[:1000])
            )


def to_dt_now_plus(delay_s: float) -> Any:
    """``now() + delay`` computed by the database (one clock for every worker)."""
    return func.now() + text(f"interval '{float(delay_s)} seconds'")
