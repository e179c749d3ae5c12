"""What every use case needs: a unit-of-work factory, the process's airspace view, the settings."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from app.services.airspace_view import AirspaceView
from app.services.errors import ServiceError
from app.settings import Settings

CONTRACT_TASK = "generate_contract"


@dataclass
class ServiceContext:
    uow: Callable[[], Any]  # () -> UnitOfWork (context manager)
    view: AirspaceView
    settings: Settings

    @contextlib.contextmanager
    def locked(self) -> Iterator[Any]:
        """A unit of work holding the airspace lock, with the view synced to it.

        The view's mutex is held for the whole transaction. When the transaction fails for any reason
        but a use-case error (bad input, not found: raised before the view is touched), the view is
        invalidated, so the in-memory index never runs ahead of the database.
        """
        with self.view.mutex:
            try:
                with self.uow() as uow:
                    state = uow.lock()
                    self.view.sync(uow, state)
                    yield uow
            except ServiceError:
                raise
            except BaseException:
                self.view.invalidate()
                raise
