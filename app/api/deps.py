"""FastAPI dependencies: the use cases' context (the container is built in the app's lifespan)."""

from __future__ import annotations

from fastapi import Request

from app.services.context import ServiceContext


def service_context(request: Request) -> ServiceContext:
    """The process's :class:`ServiceContext`: all a route may reach of the service."""
    return request.app.state.container.ctx


ctx = service_context  # the short name routes use: ``ctx: ServiceContext = Depends(deps.ctx)``
