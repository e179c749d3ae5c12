"""The log context of the running request or job: ``contextvars``, so threads and tasks each see theirs.

The API binds the request id (``X-Request-ID``) for each request; the worker binds the job id, the
operation id and the request id the job was queued by. :class:`app.observability.logs.ContextFilter`
copies them onto every log record.
"""

from __future__ import annotations

import contextlib
import contextvars
import re
import uuid
from collections.abc import Iterator
from contextvars import ContextVar

request_id: ContextVar[str | None] = ContextVar("request_id", default=None)
operation_id: ContextVar[str | None] = ContextVar("operation_id", default=None)
job_id: ContextVar[int | None] = ContextVar("job_id", default=None)

_REQUEST_ID = re.compile(r"^[A-Za-z0-9._:/+=-]{1,128}$")  # what we take from a client, else a new one


def clean_request_id(value: str | None) -> str:
    """The client's ``X-Request-ID`` when it is a plain token of at most 128 characters, else a new one."""
    if value is not None and _REQUEST_ID.match(value):
        return value
    return uuid.uuid4().hex


@contextlib.contextmanager
def bound(request: str | None = None, operation: str | None = None, job: int | None = None) -> Iterator[None]:
    """Bind the ids given (the others are left as they are) for the ``with`` block."""
    ctx = contextvars.copy_context()
    if request is not None:
        request_id.set(request)
    if operation is not None:
        operation_id.set(operation)
    if job is not None:
        job_id.set(job)
    try:
        yield
    finally:
        for var in (request_id, operation_id, job_id):
            var.set(ctx.get(var, None))  # type: ignore[arg-type]


def bind_operation(value: object) -> None:
    """Name the operation the rest of this request (or thread) is about, for its log lines."""
    operation_id.set(str(value))
