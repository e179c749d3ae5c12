"""F3548 ``makeUssReport`` (``POST /uss/v1/reports``): a peer tells us of a communication problem.

The ``ErrorReport`` is archived as received, under a ``report_id`` we assign, and answered (201) with
that id filled in, as utm.yaml says. The reporter is the caller's token subject. utm.yaml lists
``exchange.request_source`` as required without defining it (``uas-standards``' ErrorReport type has no
such field); when a report omits it we record the reporter there, so the stored and answered report
validates against the YAML.
"""

from __future__ import annotations

import uuid

from app.services.context import ServiceContext
from app.services.ports import JsonDict


def make_report(ctx: ServiceContext, reporter: str, report: JsonDict) -> JsonDict:
    """Store one ``ErrorReport`` dict; returns it with its new ``report_id``."""
    exchange = dict(report.get("exchange") or {})
    exchange.setdefault("request_source", reporter)
    stored = {**report, "exchange": exchange, "report_id": str(uuid.uuid4())}
    with ctx.uow() as uow:
        uow.uss_reports.add(stored["report_id"], reporter, stored)
    return stored
