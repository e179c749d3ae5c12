"""``GET /events``: the caller's operator events as server-sent events (sse-starlette).

Each event carries ``id`` (resume with the ``Last-Event-ID`` header, or ``?after=``), ``event`` (its
kind: ``state``, ``conformance``, ``off_nominal``, …) and ``data`` (JSON: id, operation_id, kind, time,
payload). Only the caller's operations' events are sent. Across API replicas: the writing transaction
NOTIFYs at commit, every process LISTENs (one connection each) and wakes its streams, which then read
the table after the last id they sent; they also re-check every ``CONFORMANCE_EVENTS_RECHECK_S``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator
from typing import Any

import anyio
from fastapi import APIRouter, Header, Query, Request
from sse_starlette.sse import EventSourceResponse

from app.api.auth import Caller
from app.api.deps import Ctx
from app.api.errors import PROBLEM_RESPONSES
from app.services.operations.events import event_out, events_after

router = APIRouter(tags=["flight"], responses=PROBLEM_RESPONSES)

PING_S = 15


def _listener(request: Request) -> Any:
    return getattr(request.app.state.container, "events", None)


@router.get(
    "/events",
    summary="Server-sent events: state changes and conformance alerts of your operations",
    response_class=EventSourceResponse,
    responses={200: {"content": {"text/event-stream": {}}, "description": "an event stream"}},
)
async def stream_events(
    request: Request,
    ctx: Ctx,
    principal: Caller,
    after: int | None = Query(None, ge=0, le=2**62, description="start after this event id"),
    last_event_id: str | None = Header(None, alias="Last-Event-ID", max_length=40),
    once: bool = Query(False, description="send what is stored after the id, then close"),
) -> EventSourceResponse:
    start = after if after is not None else _parse_id(last_event_id)
    owner = principal.subject
    loop = asyncio.get_running_loop()
    wake = asyncio.Event()

    def on_notify(who: str, _ident: int) -> None:
        if who in (owner, ""):
            loop.call_soon_threadsafe(wake.set)

    listener = _listener(request)
    recheck_s = ctx.settings.conformance.events_recheck_s

    async def gen() -> AsyncIterator[dict[str, Any]]:
        last = start
        if listener is not None and not once:
            listener.add(on_notify)
        try:
            while True:
                wake.clear()
                batch = await anyio.to_thread.run_sync(events_after, ctx, owner, last)
                for e in batch:
                    last = e.id
                    yield {"id": str(e.id), "event": e.kind, "data": json.dumps(event_out(e))}
                if once:
                    return
                if len(batch) >= 1000:
                    continue
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(wake.wait(), timeout=recheck_s)
                if await request.is_disconnected():
                    return
        finally:
            if listener is not None:
                listener.remove(on_notify)

    return EventSourceResponse(gen(), ping=PING_S)


def _parse_id(value: str | None) -> int:
    if value is None or not value.strip().isdigit():
        return 0
    return int(value.strip())
