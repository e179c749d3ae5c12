"""What every use case needs: a unit-of-work factory, the process's airspace view, the settings."""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from app.services.airspace_view import AirspaceView
from app.services.errors import NoAirspace, ServiceError
from app.services.ports import UnitOfWork, UnitOfWorkFactory
from app.services.process_ports import DecisionWaiter, ForeignIntentObserver, Metrics
from app.settings import Settings


class NoMetrics:
    """The :class:`~app.services.process_ports.Metrics` of a process that measures nothing
    (METRICS_ENABLED=false)."""

    def lock_waited(self, use_case: str, seconds: float) -> None:
        pass

    def lock_held(self, use_case: str, seconds: float) -> None:
        pass

    def planned(self, seconds: float, expansions: int, found: bool) -> None:
        pass

    def job_stage(self, stage: str, seconds: float) -> None:
        pass

    def aircraft_simulated(self, count: int) -> None:
        pass

    def conformance_transition(self, from_state: str, to_state: str) -> None:
        pass

    def telemetry_ingested(self, reports: int) -> None:
        pass

    def telemetry_refused(self, reports: int, reason: str) -> None:
        pass

    def view_synced(self, kind: str, seconds: float) -> None:
        pass


def caller_use_case(depth: int) -> str:
    """The use case ``depth`` frames up: its module without ``app.services.`` (``operations.submit``)."""
    name = str(sys._getframe(depth + 1).f_globals.get("__name__", "?"))
    return name.removeprefix("app.services.")


@dataclass
class ServiceContext:
    """The use cases' view of the process: built once by the composition root (:mod:`app.bootstrap`).

    ``wait_decided`` blocks until a decision notice (or a time-out); it is separate from the unit of
    work because it holds its own listening connection while no transaction is open.
    ``foreign_intent_observers`` are told of every peer intent stored, in its transaction.
    """

    uow: UnitOfWorkFactory
    view: AirspaceView
    settings: Settings
    wait_decided: DecisionWaiter
    foreign_intent_observers: tuple[ForeignIntentObserver, ...] = ()
    metrics: Metrics = field(default_factory=NoMetrics)
    # entered around every locked() (lock wait and hold): a worker raises its thread's CPU priority
    lock_priority: Callable[[], contextlib.AbstractContextManager[None]] = contextlib.nullcontext
    # one zones-only locked() of this process at a time (the contract commits): the others wait here,
    # not in the database's queue for the airspace lock, where an API request would wait behind them all
    turnstile: threading.Lock = field(default_factory=threading.Lock)

    @contextlib.contextmanager
    def locked(
        self, index: bool = True, use_case: str | None = None, constraints: bool = False
    ) -> Iterator[UnitOfWork]:
        """A unit of work holding the airspace lock, with the view synced to it.

        The view is first brought up to the last committed sequence number without the lock (a
        snapshot: every change stamped up to it has committed), so that under the lock only what
        committed since is applied and the lock is held no longer than the use case needs.
        ``index=False`` is for use cases that read only the base airspace (frame, bounds) from the view,
        never the occupancy or the constraints (``POST /constraints``): the view is synced only when its
        airspace version is not the locked one, and later syncs apply what they skipped. With
        ``constraints`` as well (a contract commit: it proves against the constraints and checks the
        others' volumes in the database), only the active constraints are brought up to the lock, under
        the view's ``zones_mutex`` alone, not its mutex: a commit never waits for a search or a
        catch-up sync in the same process. Such commits of one process take the ``turnstile`` one at a
        time (as the mutex made them do), so that only one of them queues for the database lock. A
        new airspace version is then left to the caller, who compares
        :attr:`AirspaceView.airspace_version` with the one it worked on.

        The view's mutex is held for the whole transaction. When the transaction fails for any reason
        but a use-case error (bad input, not found: raised before the view is touched), the view is
        invalidated, so the in-memory index never runs ahead of the database.

        ``lock_priority`` is entered first and left last (a worker's thread holds the lock at the
        API's CPU priority, not at its own lower one). ``metrics`` gets the lock's wait (the view's
        mutex, then the database lock) and hold (until the commit or roll-back ends), in seconds,
        labelled ``use_case`` (default: the caller's module).
        """
        use_case = use_case or caller_use_case(2)  # 2: contextlib's __enter__, then the caller
        t0 = time.perf_counter()
        zones_only = constraints and not index  # a contract commit: never waits for the view's mutex
        with self.lock_priority(), self.turnstile if zones_only else self.view.mutex:
            waited = time.perf_counter() - t0
            held_from: float | None = None
            try:
                if index:
                    self.presync()
                with self.uow() as uow:
                    t1 = time.perf_counter()
                    state = uow.lock()
                    held_from = time.perf_counter()
                    self.metrics.lock_waited(use_case, waited + held_from - t1)
                    version = self.view.airspace_version
                    if zones_only:  # (a new airspace version is left alone: the caller sees it)
                        if state.airspace_id is not None:
                            self.view.sync(uow, state, occupancy=False)
                    elif index or state.airspace_id is None or version != state.airspace_version:
                        self.view.sync(uow, state)
                    yield uow
            except ServiceError:
                raise
            except BaseException:
                self.view.invalidate()
                raise
            finally:
                if held_from is not None:
                    self.metrics.lock_held(use_case, time.perf_counter() - held_from)

    def sync_zones(self) -> None:
        """The view's constraints up to the last committed state without the lock (a contract job
        before it simulates); a new airspace version is loaded in full, the view's mutex taken before
        a connection as :meth:`presync` does (raises NoAirspace before any import)."""
        with self.uow() as uow:
            state = uow.state.peek()
            if state.airspace_id is not None and self.view.airspace_version == state.airspace_version:
                self.view.sync(uow, state, occupancy=False)
                return
        self.presync()
        if self.view.airspace_version is None:
            raise NoAirspace()

    def presync(self) -> None:
        """Sync the view to the last committed state without the lock (nothing when no airspace yet)."""
        with self.view.mutex, self.uow() as uow:
            state = uow.state.peek()
            if state.airspace_id is not None:
                self.view.sync(uow, state)
