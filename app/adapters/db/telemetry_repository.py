"""Repositories of flight conformance: telemetry, operator events, the operation's conformance columns.

Telemetry ingest is one statement per batch (``INSERT ... SELECT FROM jsonb_to_recordset(...) ON
CONFLICT DO NOTHING``, with the operation's ``last_report_at`` moved on in the same statement): one
round trip whatever the batch size, idempotent on (operation_id, time), and inside the caller's
transaction (a batch is stored whole or not at all).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any
from uuid import UUID

from sqlalchemy import Connection, Row, select, text

from app.adapters.db import tables as t
from app.adapters.db.convert import from_dt, to_dt
from app.adapters.db.repositories import _operation
from app.services.records.flight import FlightStatus, OperatorEvent, PositionReport, TelemetryRecord
from app.services.records.operations import OperationRecord

# One statement per batch: the reports arrive as one JSON array (cheap to send), are inserted with
# ON CONFLICT DO NOTHING (a retried batch is stored once) and the operation's last_report_at moves on.
_INSERT = text(
    """
    WITH r AS (
        SELECT * FROM jsonb_to_recordset(CAST(:rows AS jsonb))
            AS r(time float8, lon float8, lat float8, altitude_m float8, ground_speed_mps float8,
                 track_deg float8, accuracy_h_m float8, accuracy_v_m float8, conforming boolean)
    ), ins AS (
        INSERT INTO telemetry (operation_id, time, position, altitude_m, ground_speed_mps, track_deg,
                               accuracy_h_m, accuracy_v_m, conforming)
        SELECT :op, to_timestamp(r.time), ST_SetSRID(ST_MakePoint(r.lon, r.lat), 4326), r.altitude_m,
               r.ground_speed_mps, r.track_deg, r.accuracy_h_m, r.accuracy_v_m, r.conforming
          FROM r
        ON CONFLICT (operation_id, time) DO NOTHING
        RETURNING 1
    ), touched AS (
        UPDATE operations
           SET last_report_at = greatest(last_report_at, (SELECT to_timestamp(max(r.time)) FROM r))
         WHERE id = :op
    )
    SELECT count(*) FROM ins
    """
)

# named as TelemetryRecord's fields
_COLUMNS = (
    "operation_id, CAST(extract(epoch FROM time) AS float8) AS time, ST_X(position) AS lon, "
    "ST_Y(position) AS lat, altitude_m, ground_speed_mps, track_deg, accuracy_h_m, accuracy_v_m, conforming, "
    "CAST(extract(epoch FROM received_at) AS float8) AS received_at"
)


class TelemetryRepository:
    def __init__(self, conn: Connection) -> None:
        self.conn = conn

    def add_batch(
        self, operation_id: UUID, reports: Sequence[PositionReport], conforming: Sequence[bool]
    ) -> int:
        """Store the reports with the monitor's verdict on each (reports already stored at the same time
        are skipped) and move the operation's ``last_report_at`` to the newest; returns the rows added."""
        if not reports:
            return 0
        rows = [{**vars(r), "conforming": bool(ok)} for r, ok in zip(reports, conforming, strict=True)]
        return int(self.conn.execute(_INSERT, {"op": operation_id, "rows": json.dumps(rows)}).scalar_one())

    def lock_operation(self, operation_id: UUID) -> tuple[OperationRecord, FlightStatus] | None:
        """The operation, row-locked (FOR UPDATE), with its conformance columns: one round trip."""
        row = self.conn.execute(
            select(t.operations).where(t.operations.c.id == operation_id).with_for_update()
        ).one_or_none()
        return None if row is None else (_operation(row), _status(row))

    def after(
        self, operation_id: UUID, after: float | None = None, limit: int = 1000
    ) -> list[TelemetryRecord]:
        """Reports of one operation with time > ``after`` (POSIX s), oldest first."""
        rows = self.conn.execute(
            text(
                f"SELECT {_COLUMNS} FROM telemetry WHERE operation_id = :op AND time > :after "
                "ORDER BY time LIMIT :limit"
            ),
            {"op": operation_id, "after": to_dt(after if after is not None else 0.0), "limit": limit},
        )
        return [_report(r) for r in rows]

    def latest(self, operation_id: UUID) -> TelemetryRecord | None:
        row = self.conn.execute(
            text(f"SELECT {_COLUMNS} FROM telemetry WHERE operation_id = :op ORDER BY time DESC LIMIT 1"),
            {"op": operation_id},
        ).one_or_none()
        return None if row is None else _report(row)

    def latest_of(self, operation_ids: list[UUID]) -> dict[UUID, TelemetryRecord]:
        """The newest report of each operation (those with none are absent)."""
        if not operation_ids:
            return {}
        rows = self.conn.execute(
            text(
                f"SELECT r.* FROM unnest(CAST(:ids AS uuid[])) AS i(id) CROSS JOIN LATERAL "
                f"(SELECT {_COLUMNS} FROM telemetry WHERE operation_id = i.id ORDER BY time DESC LIMIT 1) r"
            ),
            {"ids": operation_ids},
        )
        return {r.operation_id: _report(r) for r in rows}


def _report(row: Row) -> TelemetryRecord:
    return TelemetryRecord(**row._mapping)


class OperatorEventRepository:
    """The operator event streams (table ``operator_events``); NOTIFY at commit is the caller's job."""

    def __init__(self, conn: Connection) -> None:
        self.conn = conn

    def add(self, owner: str, operation_id: UUID | None, kind: str, payload: dict[str, Any]) -> OperatorEvent:
        row = self.conn.execute(
            text(
                "INSERT INTO operator_events (owner, operation_id, kind, payload) "
                "VALUES (:owner, :op, :kind, CAST(:payload AS jsonb)) "
                "RETURNING id, extract(epoch FROM time) AS ts"
            ),
            {"owner": owner, "op": operation_id, "kind": kind, "payload": _json(payload)},
        ).one()
        return OperatorEvent(int(row.id), owner, operation_id, kind, dict(payload), float(row.ts))

    def after(self, owner: str, after_id: int = 0, limit: int = 1000) -> list[OperatorEvent]:
        return self._page("owner", owner, after_id, limit)

    def of_operation(self, operation_id: UUID, after_id: int = 0, limit: int = 1000) -> list[OperatorEvent]:
        return self._page("operation_id", operation_id, after_id, limit)

    def _page(self, column: str, value: Any, after_id: int, limit: int) -> list[OperatorEvent]:
        """Up to ``limit`` events with ``column`` (a name from this class) = ``value`` after ``after_id``."""
        rows = self.conn.execute(
            text(
                "SELECT id, owner, operation_id, kind, payload, extract(epoch FROM time) AS ts "
                f"FROM operator_events WHERE {column} = :value AND id > :after ORDER BY id LIMIT :limit"
            ),
            {"value": value, "after": after_id, "limit": limit},
        )
        return [_event(r) for r in rows]

    def last_id(self) -> int:
        return int(self.conn.execute(text("SELECT coalesce(max(id), 0) FROM operator_events")).scalar_one())


def _json(payload: dict[str, Any]) -> str:
    return json.dumps(payload)


def _event(row: Row) -> OperatorEvent:
    return OperatorEvent(
        id=int(row.id),
        owner=row.owner,
        operation_id=row.operation_id,
        kind=row.kind,
        payload=dict(row.payload or {}),
        time=float(row.ts),
    )


def _status(row: Row) -> FlightStatus:
    return FlightStatus(
        flight_model=row.flight_model,
        activated_at=from_dt(row.activated_at),
        ended_at=from_dt(row.ended_at),
        last_report_at=from_dt(row.last_report_at),
        nonconforming_since=from_dt(row.nonconforming_since),
        conformance_reason=row.conformance_reason,
    )


class FlightStatusRepository:
    """The conformance columns of ``operations`` (migration 0102)."""

    def __init__(self, conn: Connection) -> None:
        self.conn = conn

    def get(self, operation_id: UUID) -> FlightStatus | None:
        row = self.conn.execute(
            text(
                "SELECT flight_model, activated_at, ended_at, last_report_at, nonconforming_since, "
                "conformance_reason FROM operations WHERE id = :id"
            ),
            {"id": operation_id},
        ).one_or_none()
        return None if row is None else _status(row)

    def save(self, operation_id: UUID, status: FlightStatus) -> None:
        self.conn.execute(
            text(
                "UPDATE operations SET flight_model = CAST(:fm AS jsonb), activated_at = :a, ended_at = :e, "
                "last_report_at = :r, nonconforming_since = :n, conformance_reason = :why WHERE id = :id"
            ),
            {
                "id": operation_id,
                "fm": None if status.flight_model is None else _json(status.flight_model),
                "a": to_dt(status.activated_at),
                "e": to_dt(status.ended_at),
                "r": to_dt(status.last_report_at),
                "n": to_dt(status.nonconforming_since),
                "why": status.conformance_reason,
            },
        )

    def touch_report(self, operation_id: UUID, last_report_at: float) -> None:
        """Record the newest report time (never moves back)."""
        self.conn.execute(
            text("UPDATE operations SET last_report_at = greatest(last_report_at, :r) WHERE id = :id"),
            {"id": operation_id, "r": to_dt(last_report_at)},
        )

    def silent(self, states: list[str], before: float) -> list[UUID]:
        """Operations in one of ``states`` whose last report (or activation), and departure, are older than
        ``before`` (on the pad silence is no gap)."""
        rows = self.conn.execute(
            text(
                "SELECT id FROM operations WHERE state = ANY(CAST(:states AS text[])) "
                "AND greatest(coalesce(last_report_at, activated_at), departure) < :before ORDER BY id"
            ),
            {"states": states, "before": to_dt(before)},
        )
        return list(rows.scalars())
