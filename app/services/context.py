"""What every use case needs: a unit-of-work factory, the process's airspace view, the settings."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

from app.services.airspace_view import AirspaceView
from app.services.errors import ServiceError
from app.services.ports import DecisionWaiter, ForeignIntentObserver, UnitOfWork, UnitOfWorkFactory
from app.settings import Settings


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

    @contextlib.contextmanager
    def locked(self, index: bool = True) -> Iterator[UnitOfWork]:
        """A unit of work holding the airspace lock, with the view synced to it.

        The view is first brought up to the last committed sequence number without the lock (a
        snapshot: every change stamped up to it has committed), so that under the lock only what
        committed since is applied and the lock is held no longer than the use case needs.
        ``index=False`` is for use cases that read only the base airspace (frame, bounds) from the view,
        never the occupancy or the constraints (``POST /constraints``): the view is synced only when its
        airspace version is not the locked one, and later syncs apply what they skipped.

        The view's mutex is held for the whole transaction. When the transaction fails for any reason
        but a use-case error (bad input, not found: raised before the view is touched), the view is
        invalidated, so the in-memory index never runs ahead of the database.
        """
        with self.view.mutex:
            try:
                if index:
                    self.presync()
                with self.uow() as uow:
                    state = uow.lock()
                    version = self.view.airspace_version
                    if index or state.airspace_id is None or version != state.airspace_version:
                        self.view.sync(uow, state)
                    yield uow
            except ServiceError:
                raise
            except BaseException:
                self.view.invalidate()
                raise

    def presync(self) -> None:
        """Sync the view to the last committed state without the lock (nothing when no airspace yet)."""
        with self.view.mutex, self.uow() as uow:
            state = uow.state.peek()
            if state.airspace_id is not None:
                self.view.sync(uow, state)
