"""Composition root shared by the API, the worker and the CLI: settings -> engine -> use-case context."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

from sqlalchemy import Engine

from app.adapters.db.engine import make_engine
from app.adapters.db.uow import UnitOfWork
from app.services.airspace_view import AirspaceView
from app.services.context import ServiceContext
from app.settings import Settings, load_settings


@dataclass
class Container:
    """The process's long-lived objects. ``close()`` releases the connection pool."""

    settings: Settings
    engine: Engine
    ctx: ServiceContext

    def close(self) -> None:
        self.engine.dispose()


def build(settings: Settings | None = None) -> Container:
    settings = settings or load_settings()
    engine = make_engine(settings.database)
    ctx = ServiceContext(
        uow=partial(UnitOfWork, engine), view=AirspaceView(settings.planning), settings=settings
    )
    return Container(settings=settings, engine=engine, ctx=ctx)
