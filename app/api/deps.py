"""FastAPI dependencies: the use cases' context (the container is built in the app's lifespan).

Routes declare what they need with the ``Annotated`` aliases here and in :mod:`app.api.auth`
(``ctx: Ctx``, ``principal: Caller``), FastAPI's way of writing a dependency once.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from app.services.context import ServiceContext


def service_context(request: Request) -> ServiceContext:
    """The process's :class:`ServiceContext`: all a route may reach of the service."""
    return request.app.state.container.ctx


#: A route parameter ``ctx: Ctx`` is the process's service context.
Ctx = Annotated[ServiceContext, Depends(service_context)]
