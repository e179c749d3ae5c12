"""The InterUSS automated-testing flight_planning v1 interface (``flight_planning.yaml`` 0.7.0).

Mounted at ``/flight_planning/v1``; paths, scopes and bodies as the interface says:

* ``GET /status`` (``interuss.flight_planning.direct_automated_test``): Ready once the database answers;
* ``POST /clear_area_requests`` (direct_automated_test): ends every flight of ours meeting the extent;
* ``PUT /flight_plans/{flight_plan_id}`` (``interuss.flight_planning.plan``): plan, modify, activate,
  declare off-nominal or close a flight; a refusal is ``planning_result: Rejected`` with HTTP 200;
* ``DELETE /flight_plans/{flight_plan_id}`` (plan or direct_automated_test): close it (404 when unknown).
  The 0.7.0 YAML declares direct_automated_test, but InterUSS's client (``V1FlightPlannerClient``) sends
  plan and their reference USS (mock_uss) accepts it, so either scope is enough;
* ``GET /user_notifications?after=…&before=…`` (plan): what the virtual user was shown.

Handlers stay thin: bodies are checked by :mod:`app.api.flight_planning_models`, the work is in
:mod:`app.services.flight_planning.plans`.
"""

from __future__ import annotations

from typing import Annotated, Any
from uuid import UUID

from fastapi import APIRouter, Depends, Path, Query

from app.api import flight_planning_models as m
from app.api.auth import (
    AUTH_RESPONSES,
    SCOPE_FLIGHT_PLANNING_PLAN,
    SCOPE_FLIGHT_PLANNING_TEST,
    Principal,
    require_scopes,
)
from app.api.deps import Ctx
from app.api.errors import PROBLEM_RESPONSES
from app.api.wire import WireRoute, camel_case_operation_id
from app.domain.volume4d import Volume4DError, parse_rfc3339
from app.services.errors import BadRequest, InvalidInput
from app.services.flight_planning import plans as fp

router = APIRouter(
    prefix="/flight_planning/v1",
    tags=["flight_planning (InterUSS automated testing v1)"],
    responses={**AUTH_RESPONSES, **PROBLEM_RESPONSES},
    route_class=WireRoute,
    generate_unique_id_function=camel_case_operation_id,  # GetStatus, UpsertFlightPlan, ... as the YAML's
)
plan_principal = require_scopes(SCOPE_FLIGHT_PLANNING_PLAN)
PlanCaller = Annotated[Principal, Depends(plan_principal)]  # the test driver planning a flight
test_director = require_scopes(SCOPE_FLIGHT_PLANNING_TEST)
# DELETE: the YAML's direct_automated_test, or the plan scope InterUSS's own client sends (their mock_uss
# accepts both); a token with neither is 403.
plan_or_test_director = require_scopes(SCOPE_FLIGHT_PLANNING_PLAN, SCOPE_FLIGHT_PLANNING_TEST, any_of=True)

FlightPlanIdPath = Path(
    description="A UUID-formatted string identifying the user's flight plan intent (version 4).",
    min_length=36,
    max_length=36,
    pattern=m.FLIGHT_PLAN_ID,
)


def _plan_id(value: str) -> UUID:
    try:
        return UUID(value)
    except ValueError:
        raise InvalidInput(f"flight_plan_id {value!r} is not a UUID") from None


@router.get(
    "/status",
    response_model=m.StatusResponse,
    summary="Status of this automated testing interface",
    dependencies=[Depends(test_director)],
)
def get_status(c: Ctx) -> Any:
    return fp.status(c)


@router.post(
    "/clear_area_requests",
    response_model=m.ClearAreaResponse,
    summary="Clear area: end every flight of ours meeting the extent",
    dependencies=[Depends(test_director)],
)
def clear_area(body: m.ClearAreaRequest, c: Ctx) -> Any:
    return fp.clear_area(c, body.model_dump(exclude_none=True))


@router.put(
    "/flight_plans/{flight_plan_id}",
    response_model=m.UpsertFlightPlanResponse,
    summary="Upsert flight plan (a refused plan is planning_result Rejected, HTTP 200)",
)
def upsert_flight_plan(
    body: m.UpsertFlightPlanRequest,
    p: PlanCaller,
    c: Ctx,
    flight_plan_id: str = FlightPlanIdPath,
) -> Any:
    return fp.upsert_flight_plan(c, p.subject, _plan_id(flight_plan_id), body.model_dump(exclude_none=True))


@router.delete(
    "/flight_plans/{flight_plan_id}",
    response_model=m.DeleteFlightPlanResponse,
    summary="Close flight plan",
    dependencies=[Depends(plan_or_test_director)],
)
def delete_flight_plan(c: Ctx, flight_plan_id: str = FlightPlanIdPath) -> Any:
    return fp.delete_flight_plan(c, _plan_id(flight_plan_id))


@router.get(
    "/user_notifications",
    response_model=m.QueryUserNotificationsResponse,
    summary="User notifications observed by the virtual user between after and before",
    responses={400: PROBLEM_RESPONSES[422] | {"description": "after is missing or a time is invalid"}},
)
def query_user_notifications(
    p: PlanCaller,
    c: Ctx,
    after: str | None = Query(
        None,
        description="required: no notification observed before this time (RFC 3339)",
        max_length=40,
        json_schema_extra={"format": "date-time"},
    ),
    before: str | None = Query(
        None, description="no notification observed after this time (default: now)", max_length=40
    ),
) -> Any:
    if after is None:
        raise BadRequest("the 'after' query parameter is required")
    try:
        t0 = parse_rfc3339(after, "after")
        t1 = parse_rfc3339(before, "before") if before is not None else None
    except Volume4DError as exc:
        raise BadRequest(str(exc)) from None
    if t1 is not None and t1 < t0:
        raise BadRequest("'before' must not be earlier than 'after'")
    return fp.user_notifications(c, p.subject, t0, t1)
