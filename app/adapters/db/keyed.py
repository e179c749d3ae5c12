"""Statements on a table keyed by its ``id`` column: read one row (optionally locked), upsert one row;
and the repository bases (:class:`Repository`, :class:`KeyedRepository`)."""

from __future__ import annotations

from typing import Any, ClassVar, Generic, TypeVar
from uuid import UUID

from sqlalchemy import Connection, Row, Table, func, select
from sqlalchemy.dialects.postgresql import insert as pg_insert

R = TypeVar("R")


def get_row(conn: Connection, table: Table, key: Any, for_update: bool = False) -> Row[Any] | None:
    """The row of ``table`` whose ``id`` is ``key``, locked ``FOR UPDATE`` when asked; None if absent."""
    q = select(table).where(table.c.id == key)
    if for_update:
        q = q.with_for_update()
    return conn.execute(q).one_or_none()


def upsert_row(conn: Connection, table: Table, values: dict[str, Any]) -> None:
    """INSERT ``values``; on a clash of ``id``, UPDATE the other given columns and ``updated_at = now()``."""
    stmt = pg_insert(table).values(**values)
    update_cols: dict[str, Any] = {k: stmt.excluded[k] for k in values if k != "id"}
    update_cols["updated_at"] = func.now()
    conn.execute(stmt.on_conflict_do_update(index_elements=[table.c.id], set_=update_cols))


class Repository:
    """A repository: it works on the unit of work's connection (one transaction)."""

    def __init__(self, conn: Connection) -> None:
        self.conn = conn


class KeyedRepository(Repository, Generic[R]):
    """A repository of one ``table`` keyed by ``id``, whose rows it reads as records (:meth:`to_record`)."""

    table: ClassVar[Table]

    def to_record(self, row: Row[Any]) -> R:
        """The record of one row of ``table``."""
        raise NotImplementedError

    def get(self, key: UUID, for_update: bool = False) -> R | None:
        """The record whose ``id`` is ``key`` (its row locked ``FOR UPDATE`` when asked), None if absent."""
        row = get_row(self.conn, self.table, key, for_update)
        return None if row is None else self.to_record(row)
