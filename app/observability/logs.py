"""Log format of every process: one JSON object per line (``LOG_FORMAT=json``) or readable text.

Each line carries the time (UTC, ISO 8601), level, logger and message, and the ids bound in
:mod:`app.observability.context`: ``request_id``, ``operation_id``, ``job_id`` (only those set).
"""

from __future__ import annotations

import json
import logging
import sys
from datetime import UTC, datetime

from app.observability import context

_IDS = ("request_id", "operation_id", "job_id")


class ContextFilter(logging.Filter):
    """Copies the bound ids onto each record (a record's own ``extra=`` ids win)."""

    def filter(self, record: logging.LogRecord) -> bool:
        for name, var in (
            ("request_id", context.request_id),
            ("operation_id", context.operation_id),
            ("job_id", context.job_id),
        ):
            if getattr(record, name, None) is None:
                setattr(record, name, var.get())
        return True


class JsonFormatter(logging.Formatter):
    """``{"time", "level", "logger", "message", request_id?, operation_id?, job_id?, exc_info?}``."""

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, object] = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        for name in _IDS:
            value = getattr(record, name, None)
            if value is not None:
                out[name] = value
        if record.exc_info:
            out["exc_info"] = self.formatException(record.exc_info)
        return json.dumps(out, ensure_ascii=False, default=str)


class TextFormatter(logging.Formatter):
    """``time level logger [request=... operation=... job=...]: message``."""

    def __init__(self) -> None:
        super().__init__("%(asctime)s %(levelname)s %(name)s%(ids)s: %(message)s")

    def format(self, record: logging.LogRecord) -> str:
        ids = [f"{n.split('_')[0]}={getattr(record, n)}" for n in _IDS if getattr(record, n, None)]
        record.ids = f" [{' '.join(ids)}]" if ids else ""
        return super().format(record)


def configure(fmt: str = "json", level: str = "INFO") -> None:
    """Route every logger (uvicorn's and procrastinate's too) to stderr in ``fmt``, at ``level``."""
    handler = logging.StreamHandler(sys.stderr)
    handler.addFilter(ContextFilter())
    handler.setFormatter(JsonFormatter() if fmt == "json" else TextFormatter())
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level.upper())
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        logger = logging.getLogger(name)
        logger.handlers = []
        logger.propagate = True
