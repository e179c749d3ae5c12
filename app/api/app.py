"""FastAPI app factory: the container (engine, airspace view) opens and closes in the lifespan."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from app.api.errors import install_error_handlers
from app.api.routes import airspace, health, map, operations
from app.bootstrap import Container, build
from app.settings import Settings

DESCRIPTION = """Strategic deconfliction for urban air mobility: one-shot A* routes through a shared
airspace and Monte-Carlo ellipse operational-volume contracts. Submit an intent with `POST /operations`;
a worker fits its contract, which is checked against every committed volume before it is Accepted.
Errors are RFC 9457 `application/problem+json`."""


def create_app(settings: Settings | None = None, container: Container | None = None) -> FastAPI:
    """The API. With ``container`` the caller owns it; otherwise the lifespan builds and closes one."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        own = container is None
        app.state.container = container or build(settings)
        try:
            yield
        finally:
            if own:
                app.state.container.close()

    app = FastAPI(
        title="UAM strategic deconfliction", version="0.1.0", description=DESCRIPTION, lifespan=lifespan
    )
    install_error_handlers(app)
    app.include_router(operations.router)
    app.include_router(airspace.router)
    app.include_router(health.router)
    app.include_router(map.router)  # the offline /map page (app/api/static)
    return app
