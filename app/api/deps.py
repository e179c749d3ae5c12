"""FastAPI dependencies: the process's container (built in the app's lifespan)."""

from __future__ import annotations

from fastapi import Request

from app.bootstrap import Container
from app.services.context import ServiceContext


def container(request: Request) -> Container:
    return request.app.state.container


def ctx(request: Request) -> ServiceContext:
    return request.app.state.container.ctx
