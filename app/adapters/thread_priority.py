"""A thread's CPU priority raised while it holds the airspace lock (Linux: each thread has its own nice).

A contract worker runs at ``WORKER_NICE`` so that the API's answers get the CPU first. But a worker
thread that holds the airspace lock at that level waits for the CPU behind the worker's own
simulations, while the API, which needs the same lock, waits for it: a priority inversion. So the
thread that takes the lock runs at ``WORKER_LOCK_NICE`` until it lets it go. Lowering a nice level
needs root or ``CAP_SYS_NICE`` (``docker-compose.yml`` grants it to the worker); without it the
thread keeps its level and this says so once.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
from collections.abc import Iterator

log = logging.getLogger(__name__)


class ThreadPriority:
    """``with priority():`` runs the calling thread at nice ``level``, then back at its own level."""

    def __init__(self, level: int) -> None:
        self.level = level
        self._allowed = True

    @contextlib.contextmanager
    def __call__(self) -> Iterator[None]:
        tid = threading.get_native_id()
        before = os.getpriority(os.PRIO_PROCESS, tid)
        if not self._allowed or before == self.level:
            yield
            return
        try:
            os.setpriority(os.PRIO_PROCESS, tid, self.level)
        except PermissionError:
            self._allowed = False
            log.warning(
                "cannot run the lock holder at nice %d (needs CAP_SYS_NICE): it keeps nice %d",
                self.level,
                before,
            )
            yield
            return
        try:
            yield
        finally:
            os.setpriority(os.PRIO_PROCESS, tid, before)
