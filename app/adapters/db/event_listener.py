"""Operator events across API replicas: one LISTEN connection per process, fanned out to callbacks.

The transaction that records an event NOTIFYs ``uam_operator_events`` with ``"<owner> <id>"`` at
commit. :class:`EventListener` runs a daemon thread that LISTENs and calls every registered callback
with (owner, id). A notification is only a wake-up: readers fetch from the table after the last id
they sent, so a missed one costs at most the readers' own re-check interval.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from psycopg import sql

from app.adapters.db.engine import listen_connection
from app.settings import DatabaseSettings

log = logging.getLogger(__name__)

EVENTS_CHANNEL = "uam_operator_events"
Callback = Callable[[str, int], None]


class EventListener:
    """``add(cb)`` / ``remove(cb)``; the thread starts with the first callback and lives with the process."""

    def __init__(self, settings: DatabaseSettings) -> None:
        self.settings = settings
        self._callbacks: set[Callback] = set()
        self._mutex = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def add(self, callback: Callback) -> None:
        with self._mutex:
            self._callbacks.add(callback)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="event-listener", daemon=True)
                self._thread.start()

    def remove(self, callback: Callback) -> None:
        with self._mutex:
            self._callbacks.discard(callback)

    def close(self) -> None:
        self._stop.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                with listen_connection(self.settings) as conn:
                    conn.execute(sql.SQL("LISTEN {}").format(sql.Identifier(EVENTS_CHANNEL)))
                    self._fan_out("", 0)  # (re)connected: readers re-check what they may have missed
                    while not self._stop.is_set():
                        for note in conn.notifies(timeout=1.0):
                            owner, _, ident = note.payload.rpartition(" ")
                            self._fan_out(owner, int(ident) if ident.isdigit() else 0)
            except Exception as exc:  # database away: retry
                log.warning("operator event listener: %s; reconnecting", exc)
                time.sleep(1.0)

    def _fan_out(self, owner: str, ident: int) -> None:
        with self._mutex:
            callbacks = list(self._callbacks)
        for cb in callbacks:
            try:
                cb(owner, ident)
            except Exception:  # one broken reader must not stop the others
                log.exception("operator event callback failed")
