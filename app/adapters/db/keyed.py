"""Statements on a table keyed by its ``id`` column: read one row (optionally locked), upsert one row."""

from __future__ import annotations

from typing import Any

from sqlalchemy import Connection, Row, Table, func, select
from sqlalchemy.dialects.postgresql import insert as pg_insert


def get_row(conn: Connection, table: Table, key: Any, for_update: bool = False) -> Row[Any] | None:
    """The row of ``table`` whose ``id`` is ``key``, locked ``FOR UPDATE`` when asked; None if absent."""
    q = select(table).where(table.c.id == key)
    if for_update:
        q = q.with_for_update()
    return conn.execute(q).one_or_none()


def upsert_row(conn: Connection, table: Table, values: dict[str, Any]) -> None:
    """INSERT ``values``; on a clash of ``id``, UPDATE the other given columns and ``updated_at = now()``."""
    stmt = pg_insert(table).values(**values)
    update_cols = {k: stmt.excluded[k] for k in values if k != "id"}
    update_cols["updated_at"] = func.now()
    conn.execute(stmt.on_conflict_do_update(index_elements=[table.c.id], set_=update_cols))
