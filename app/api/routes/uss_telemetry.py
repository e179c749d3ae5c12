"""F3548 ``GET /uss/v1/operational_intents/{entityid}/telemetry``: the newest position of one of our
off-nominal (Nonconforming or Contingent) intents, for USS peers.

Scope ``utm.conformance_monitoring_sa`` (F3548) or ``utm.strategic_coordination``. 404 unknown, 409 an
intent that provides no telemetry (not off-nominal), 412 no telemetry yet; errors are problem+json.
"""

from __future__ import annotations

from typing import Any
from uuid import UUID

from fastapi import APIRouter, Depends, Request

from app.api.auth import AUTH_RESPONSES, SCOPE_STRATEGIC_COORDINATION, require_scopes
from app.api.deps import Ctx
from app.api.errors import PROBLEM_RESPONSES, problem
from app.services.uss.telemetry import NoTelemetry, get_telemetry

SCOPE_CONFORMANCE_MONITORING = "utm.conformance_monitoring_sa"

router = APIRouter(tags=["uss (ASTM F3548-21)"], responses={**AUTH_RESPONSES, **PROBLEM_RESPONSES})
telemetry_reader = require_scopes(SCOPE_CONFORMANCE_MONITORING, SCOPE_STRATEGIC_COORDINATION, any_of=True)


@router.get(
    "/uss/v1/operational_intents/{entityid}/telemetry",
    summary="Telemetry of one of our off-nominal operational intents (GetOperationalIntentTelemetryResponse)",
    responses={412: {"description": "No telemetry data is available"}},
    dependencies=[Depends(telemetry_reader)],
)
def operational_intent_telemetry(entityid: UUID, request: Request, ctx: Ctx) -> Any:
    try:
        return get_telemetry(ctx, entityid)
    except NoTelemetry as exc:
        return problem(412, exc.title, exc.detail, request.url.path)
