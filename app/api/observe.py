"""Request ids, the HTTP request histogram and ``GET /metrics`` (ASGI middleware + one route).

Every answer carries ``X-Request-ID``: the client's (a plain token of at most 128 characters) or a new
one. The id is bound (:mod:`app.observability.context`) while the request runs, so every log line of
it, the access log's too, and every job it queues, carries it. ``GET /metrics`` (no token, not in the
OpenAPI document) serves this process's Prometheus registry, the figures read from the database
included (:mod:`app.adapters.metrics`, wired by the composition root).
"""

from __future__ import annotations

import json
import logging
import time

from fastapi import APIRouter, Request
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, REGISTRY, Histogram, generate_latest
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.errors import PROBLEM, problem_body
from app.observability import context

log = logging.getLogger(__name__)

HTTP_SECONDS = Histogram(
    "uam_http_request_duration_seconds",
    "HTTP requests, seconds from the request to the end of the answer",
    ["method", "route", "status"],
    buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 120.0),
)
_METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})
HEADER = b"x-request-id"

router = APIRouter()


@router.get("/metrics", include_in_schema=False)
def metrics() -> Response:
    """The Prometheus text format (a sync route: the database figures are read in the thread pool)."""
    return Response(generate_latest(REGISTRY), media_type=CONTENT_TYPE_LATEST)


async def bind_path_ids(request: Request) -> None:
    """An app-wide dependency: a route's ``{operation_id}`` names the operation in its log lines."""
    operation = request.path_params.get("operation_id")
    if operation is not None:
        context.operation_id.set(str(operation))


class RequestIdMiddleware:
    """Binds and returns ``X-Request-ID``; with ``measure``, observes :data:`HTTP_SECONDS` by route
    template (``/operations/{operation_id}``; "unmatched" when no route matched) and status.

    An exception no handler turned into an answer becomes the usual problem+json 500 here (with the
    header), rather than in Starlette's outermost layer, which no middleware wraps."""

    def __init__(self, app: ASGIApp, measure: bool = True) -> None:
        self.app = app
        self.measure = measure

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = next((v for k, v in scope["headers"] if k == HEADER), None)
        rid = context.clean_request_id(given.decode("latin-1") if given is not None else None)
        raw = rid.encode("latin-1")
        t0 = time.perf_counter()
        status = 500
        started = False

        async def send_with_id(message: Message) -> None:
            nonlocal status, started
            if message["type"] == "http.response.start":
                started = True
                status = message["status"]
                message.setdefault("headers", [])
                message["headers"] = [*message["headers"], (HEADER, raw)]
            await send(message)

        token = context.request_id.set(rid)
        try:
            await self.app(scope, receive, send_with_id)
        except Exception:
            if started:
                raise
            log.exception("unexpected error on %s", scope.get("path", "?"))
            body = problem_body(500, "Internal error", "unexpected server error", scope.get("path"))
            await send_with_id(
                {
                    "type": "http.response.start",
                    "status": 500,
                    "headers": [(b"content-type", PROBLEM.encode())],
                }
            )
            await send({"type": "http.response.body", "body": json.dumps(body).encode()})
        finally:
            context.request_id.reset(token)
            if self.measure:
                route = scope.get("route")
                template = getattr(route, "path", None) or "unmatched"
                method = scope.get("method", "OTHER")
                HTTP_SECONDS.labels(method if method in _METHODS else "OTHER", template, str(status)).observe(
                    time.perf_counter() - t0
                )
