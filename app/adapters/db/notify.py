"""Waiting for a contract decision: LISTEN on the channel the deciding transaction NOTIFYs."""

from __future__ import annotations

import time
from collections.abc import Callable

from psycopg import sql

from app.adapters.db.engine import listen_connection
from app.adapters.db.uow import NOTIFY_CHANNEL
from app.settings import DatabaseSettings

RECHECK_S = 2.0  # also re-read the state this often (a missed notification costs at most this)


def wait_until(
    settings: DatabaseSettings, operation_id: str, decided: Callable[[], bool], timeout_s: float
) -> bool:
    """Block until ``decided()`` is true (checked after each NOTIFY for this id) or the timeout passes."""
    deadline = time.monotonic() + timeout_s
    with listen_connection(settings) as conn:
        conn.execute(sql.SQL("LISTEN {}").format(sql.Identifier(NOTIFY_CHANNEL)))
        if decided():
            return True
        while (left := deadline - time.monotonic()) > 0:
            for note in conn.notifies(timeout=min(left, RECHECK_S), stop_after=1):
                if note.payload == operation_id:
                    break
            if decided():
                return True
    return False
