"""RFC 9457 problem+json for every error: one schema, one body builder, one map of error classes to
HTTP statuses (use-case errors here; authentication errors in :mod:`app.api.auth` and the body-size
middleware in :mod:`app.api.limits` build their bodies with :func:`problem_body` too)."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError, OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.services.errors import (
    BadRequest,
    Conflict,
    InvalidInput,
    NoAirspace,
    NotFound,
    NotManager,
    ServiceError,
)

log = logging.getLogger(__name__)

PROBLEM = "application/problem+json"
STATUS: dict[type[ServiceError], int] = {
    InvalidInput: 422,
    NotFound: 404,
    Conflict: 409,
    NoAirspace: 409,
    NotManager: 403,
    BadRequest: 400,
}

PROBLEM_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "type": {"type": "string"},
        "title": {"type": "string"},
        "status": {"type": "integer"},
        "detail": {"type": "string"},
        "instance": {"type": "string"},
        "problems": {"type": "array", "items": {"type": "string"}},
    },
    "required": ["type", "title", "status"],
}
PROBLEM_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"description": title, "content": {PROBLEM: {"schema": PROBLEM_SCHEMA}}}
    for code, title in ((404, "Not found"), (409, "Conflict"), (422, "Invalid input"), (503, "Unavailable"))
}


def problem_body(
    status: int, title: str, detail: str, instance: str | None = None, problems: list[str] | None = None
) -> dict[str, Any]:
    """A problem+json body (:data:`PROBLEM_SCHEMA`)."""
    body: dict[str, Any] = {"type": "about:blank", "title": title, "status": status, "detail": detail}
    if instance is not None:
        body["instance"] = instance
    if problems:
        body["problems"] = problems
    return body


def problem(
    status: int,
    title: str,
    detail: str,
    instance: str | None = None,
    problems: list[str] | None = None,
    headers: dict[str, str] | None = None,
) -> JSONResponse:
    """A problem+json response."""
    body = problem_body(status, title, detail, instance, problems)
    return JSONResponse(body, status_code=status, media_type=PROBLEM, headers=headers)


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ServiceError)
    async def _service(request: Request, exc: ServiceError) -> JSONResponse:
        status = next((code for cls, code in STATUS.items() if isinstance(exc, cls)), 400)
        return problem(status, exc.title, exc.detail, request.url.path, exc.problems)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        problems = []
        for err in exc.errors():
            loc = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "body"
            problems.append(f"{loc}: {err.get('msg', 'invalid')}")
        return problem(
            422, "Invalid input", "the request does not match the schema", request.url.path, problems
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        title = {404: "Not found", 405: "Method not allowed", 503: "Unavailable"}.get(
            exc.status_code, "HTTP error"
        )
        return problem(
            exc.status_code, title, str(exc.detail), request.url.path, headers=getattr(exc, "headers", None)
        )

    @app.exception_handler(OperationalError)
    @app.exception_handler(DBAPIError)
    async def _db(request: Request, exc: Exception) -> JSONResponse:
        log.warning("database unavailable: %s", exc)
        return problem(
            503,
            "Unavailable",
            "the database is unavailable; retry later",
            request.url.path,
            headers={"Retry-After": "2"},
        )

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unexpected error on %s", request.url.path)
        return problem(500, "Internal error", "unexpected server error", request.url.path)
