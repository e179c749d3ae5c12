"""The ASTM F3548-21 USS-to-USS surface (scope ``utm.strategic_coordination`` on every endpoint).

* ``GET /uss/v1/operational_intents/{entityid}``: details of one of our published (Accepted) intents.
* ``POST /uss/v1/operational_intents``: a peer's notification of its intent (created, updated, or deleted
  when ``operational_intent`` is absent); stored, it becomes an obstacle for our planner. 204.
* ``POST /dss/v1/operational_intent_references/query``: references of our intents meeting a 4D area, in
  the shape of the DSS's query.
* ``PUT/DELETE /subscriptions/{subscription_id}``: a peer's area of interest; we then notify its
  ``uss_base_url`` of our intents meeting the area (through the outbox, delivered by the worker).

Handlers stay thin: validation is in :mod:`app.api.f3548_models` and :mod:`app.api.limits`, the work in
:mod:`app.services` (``foreign_intents``, ``publishing``, ``subscriptions``, ``lifecycle``).
A caller that does not manage the entity gets 403 (``NotManager``, mapped in :mod:`app.api.errors`).
"""

from __future__ import annotations

import math
import time
from typing import Annotated, Any, Literal
from uuid import UUID

from fastapi import APIRouter, Depends, Query, Response
from pydantic import BaseModel, ConfigDict, Field

from app.api import f3548_models as m
from app.api.auth import (
    AUTH_RESPONSES,
    SCOPE_OPERATIONS_WRITE,
    SCOPE_STRATEGIC_COORDINATION,
    Principal,
    ensure_owner,
    require_scopes,
)
from app.api.deps import Ctx
from app.api.errors import PROBLEM_RESPONSES
from app.api.limits import LimitError, LimitSettings, check_area, check_time_window, check_vertex_count
from app.api.wire import WireRoute
from app.domain.volume4d import Volume4D
from app.services.errors import InvalidInput
from app.services.operations import lifecycle
from app.services.operations.queries import get_operation
from app.services.uss import foreign_intents, publishing, subscriptions
from app.services.uss import reports as uss_reports

router = APIRouter(
    tags=["uss (ASTM F3548-21)"], responses={**AUTH_RESPONSES, **PROBLEM_RESPONSES}, route_class=WireRoute
)
uss_principal = require_scopes(SCOPE_STRATEGIC_COORDINATION)
Peer = Annotated[Principal, Depends(uss_principal)]  # a peer USS (strategic coordination)


def _volume(v: m.Volume4D, where: str) -> Volume4D:
    return Volume4D.from_f3548(v.model_dump(exclude_none=True))


def _check_area(lim: LimitSettings, v: Volume4D, where: str) -> None:
    """The configured limits on one volume: vertex count (``LIMITS_MAX_VERTICES``) and area."""
    try:
        check_vertex_count(len(v.outline), lim.max_vertices, where)
        check_area(v.polygon_wgs84(), lim.max_area_km2, where)
    except LimitError as exc:
        raise InvalidInput(str(exc)) from None


def _check_intent_volumes(lim: LimitSettings, body: m.PutOperationalIntentDetailsParameters) -> None:
    oi = body.operational_intent
    if oi is None:
        return
    now = time.time()
    for name in ("volumes", "off_nominal_volumes"):
        items = getattr(oi.details, name)
        if len(items) > lim.max_volumes:
            raise InvalidInput(
                f"operational_intent.details.{name}: at most {lim.max_volumes} volumes (LIMITS_MAX_VOLUMES), "
                f"got {len(items)}"
            )
        for k, v in enumerate(items):
            where = f"operational_intent.details.{name}[{k}]"
            if v.time_start is None or v.time_end is None:
                raise InvalidInput(f"{where}: time_start and time_end are required")
            if v.volume.altitude_lower is None or v.volume.altitude_upper is None:
                raise InvalidInput(f"{where}: altitude_lower and altitude_upper are required")
            vol = _volume(v, where)
            try:
                check_time_window(vol.time_start, vol.time_end, now, lim.max_plan_horizon_days, where)
            except LimitError as exc:
                raise InvalidInput(str(exc)) from None
            _check_area(lim, vol, where)


@router.get(
    "/uss/v1/operational_intents/{entityid}",
    response_model=m.GetOperationalIntentDetailsResponse,
    summary="Details of one of our operational intents (F3548 getOperationalIntentDetails)",
    dependencies=[Depends(uss_principal)],
)
def get_operational_intent_details(entityid: UUID, ctx: Ctx) -> Any:
    return publishing.get_operational_intent(ctx, entityid)


@router.post(
    "/uss/v1/operational_intents",
    status_code=204,
    response_class=Response,
    summary="A peer USS notifies us of its operational intent (F3548 notifyOperationalIntentDetailsChanged)",
)
def notify_operational_intent_details_changed(
    body: m.PutOperationalIntentDetailsParameters,
    p: Peer,
    ctx: Ctx,
) -> Response:
    _check_intent_volumes(ctx.settings.limits, body)
    foreign_intents.receive_notification(ctx, p.subject, body.model_dump(exclude_none=True))
    return Response(status_code=204)


@router.post(
    "/dss/v1/operational_intent_references/query",
    response_model=m.QueryOperationalIntentReferenceResponse,
    summary="References of our operational intents meeting a 4D area (in the shape of the DSS query)",
    dependencies=[Depends(uss_principal)],
)
def query_operational_intent_references(body: m.QueryOperationalIntentReferenceParameters, ctx: Ctx) -> Any:
    if body.area_of_interest is None:
        raise InvalidInput("area_of_interest is required")
    area = _volume(body.area_of_interest, "area_of_interest")
    _check_area(ctx.settings.limits, area, "area_of_interest")
    return publishing.query_references(ctx, area)


@router.put(
    "/subscriptions/{subscription_id}",
    response_model=m.PutSubscriptionResponse,
    summary="Create or replace a peer's subscription (area of interest and base URL to notify)",
)
def put_subscription(
    subscription_id: UUID,
    body: m.PutSubscriptionParameters,
    p: Peer,
    ctx: Ctx,
    version: int | None = Query(
        None, ge=1, le=2**31 - 1, description="the current version, to update safely"
    ),
) -> Any:
    area = _volume(body.extents, "extents")
    _check_area(ctx.settings.limits, area, "extents")
    if (
        math.isfinite(area.time_start)
        and area.time_start > time.time() + ctx.settings.limits.max_plan_horizon_days * 86400
    ):
        raise InvalidInput("extents.time_start is beyond the plan horizon")
    return subscriptions.put_subscription(
        ctx, p.subject, subscription_id, body.model_dump(exclude_none=True), version
    )


@router.delete(
    "/subscriptions/{subscription_id}",
    response_model=m.DeleteSubscriptionResponse,
    summary="Delete a peer's subscription",
)
def delete_subscription(subscription_id: UUID, p: Peer, ctx: Ctx) -> Any:
    return subscriptions.delete_subscription(ctx, p.subject, subscription_id)


# -------------------------------------------------------------------- F3548 makeUssReport

#: utm.yaml lets a peer holding any of these F3548 scopes report to us.
REPORT_SCOPES = (
    SCOPE_STRATEGIC_COORDINATION,
    "utm.constraint_processing",
    "utm.constraint_management",
    "utm.conformance_monitoring_sa",
    "utm.availability_arbitration",
)


class ExchangeRecord(BaseModel):
    """F3548 ``ExchangeRecord``: the request (by the reporting USS) and response it reports on."""

    model_config = ConfigDict(extra="ignore")
    url: str = Field(max_length=4096)
    method: str = Field(max_length=16)
    headers: list[str] = Field(default_factory=list, max_length=200)
    recorder_role: Literal["Client", "Server"]
    request_time: m.Time
    request_body: str = Field("", max_length=1_000_000)
    response_time: m.Time | None = None
    response_body: str = Field("", max_length=1_000_000)
    response_code: int = Field(0, ge=0, le=2**31 - 1)
    problem: str | None = Field(None, max_length=10_000)
    request_source: str | None = Field(None, max_length=1000)


class ErrorReport(BaseModel):
    """F3548 ``ErrorReport``; ``report_id`` is assigned by us (ignored when submitted)."""

    model_config = ConfigDict(extra="ignore")
    report_id: str | None = Field(None, max_length=128)
    exchange: ExchangeRecord


@router.post(
    "/uss/v1/reports",
    status_code=201,
    response_model=ErrorReport,
    summary="A peer reports a communication problem to us (F3548 makeUssReport); archived, 201",
)
def make_uss_report(
    body: ErrorReport,
    ctx: Ctx,
    p: Principal = Depends(require_scopes(*REPORT_SCOPES, any_of=True)),
) -> Any:
    report = body.model_dump(exclude_none=True)
    report.pop("report_id", None)
    return uss_reports.make_report(ctx, p.subject, report)


# -------------------------------------------------------------------- F3548 lifecycle (operators)

lifecycle_router = APIRouter(tags=["operations"], responses={**AUTH_RESPONSES, **PROBLEM_RESPONSES})


class F3548StateIn(BaseModel):
    """A lifecycle step of an Accepted operation; ``ovn`` is the OVN you last saw (409 when stale)."""

    model_config = ConfigDict(extra="forbid")
    state: Literal["Activated", "Nonconforming", "Contingent"]
    ovn: str = Field(min_length=1, max_length=200)


class F3548StateOut(BaseModel):
    id: str
    state: str
    f3548_state: str
    ovn: str
    version: int


@lifecycle_router.put(
    "/operations/{operation_id}/f3548_state",
    response_model=F3548StateOut,
    summary="F3548 lifecycle: Accepted -> Activated <-> Nonconforming -> Contingent (end with DELETE)",
)
def put_f3548_state(
    operation_id: UUID,
    body: F3548StateIn,
    ctx: Ctx,
    p: Principal = Depends(require_scopes(SCOPE_OPERATIONS_WRITE)),
) -> Any:
    ensure_owner(p, get_operation(ctx, operation_id).owner)  # 403 for another operator
    op, state = lifecycle.change_state(ctx, operation_id, p.subject, body.state, body.ovn)
    return F3548StateOut(
        id=str(op.id), state=op.state.value, f3548_state=state, ovn=op.ovn, version=op.version
    )
