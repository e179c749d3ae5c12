"""/operations: submit, list, read, change, cancel, contract."""

from __future__ import annotations

import logging
from typing import Annotated, Any
from uuid import UUID

import anyio
from fastapi import APIRouter, Depends, Query, Request, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.api.auth import Caller, ensure_owner
from app.api.deps import Ctx
from app.api.errors import PROBLEM_RESPONSES
from app.api.render import GeoJSONResponse, feature_collection, operation_out, volume_feature
from app.api.schemas import IntentIn, LonLat, OperationChangeIn, OperationList, OperationOut, t
from app.services.errors import InvalidInput
from app.services.operations.cancel import cancel_operation
from app.services.operations.modify import IntentChange, modify_operation
from app.services.operations.queries import get_contract, get_operation, list_operations, wait_decided
from app.services.operations.submit import submit_operation
from app.services.records.operations import Endpoint, Intent, OperationState

router = APIRouter(tags=["operations"], responses=PROBLEM_RESPONSES)
log = logging.getLogger(__name__)
RETRY_AFTER_S = 5  # seconds a POST shed by a busy planner is told to wait (Retry-After)


def _endpoint(value: str | int | LonLat) -> Endpoint:
    if isinstance(value, LonLat):
        return Endpoint(lon=value.lon, lat=value.lat)
    return Endpoint(vertiport=str(value))


def wait_seconds(
    ctx: Ctx,
    wait: bool = Query(False, description="answer only once the contract job has decided"),
    timeout: float | None = Query(None, gt=0, description="seconds to wait at most with wait=true"),
) -> float | None:
    """How long ``?wait=true`` (``&timeout=``, at most ``API_MAX_WAIT_S``, 422 above) asks the answer to
    wait for the contract job's decision, in seconds; None without ``wait``."""
    api = ctx.settings.api
    if timeout is not None and timeout > api.max_wait_s:
        raise InvalidInput("invalid query", [f"timeout must be at most {api.max_wait_s:g} s"])
    return (timeout or api.default_wait_s) if wait else None


WaitFor = Annotated[float | None, Depends(wait_seconds)]


@router.post(
    "/operations",
    status_code=202,
    response_model=OperationOut,
    responses={201: {"model": OperationOut, "description": "decided (with ?wait=true, or rejected at once)"}},
    summary="Submit an intent: plan it, reserve its corridor, enqueue its contract",
)
async def post_operation(
    body: IntentIn,
    request: Request,
    response: Response,
    ctx: Ctx,
    principal: Caller,
    wait_s: WaitFor,
) -> Any:
    intent = Intent(
        origin=_endpoint(body.origin),
        destination=_endpoint(body.destination),
        earliest_departure=body.earliest_departure.timestamp(),
        latest_departure=body.latest_departure.timestamp(),
        cruise_speed_mps=body.cruise_speed_mps,
        owner=principal.subject,  # the token's subject owns the operation (body "owner" is ignored)
        priority=body.priority,
        aircraft_type=body.aircraft_type,
        altitude_lower_m=body.altitude_lower_m,
        altitude_upper_m=body.altitude_upper_m,
        monte_carlo={} if body.monte_carlo is None else body.monte_carlo.model_dump(exclude_none=True),
    )
    # planned on the API's planning threads (API_PLANNING_THREADS): a burst of POSTs queues here, not in
    # the thread pool that answers reads and polls
    limiter: anyio.CapacityLimiter = request.app.state.planning
    queue_s = ctx.settings.api.planning_queue_s
    acquired = False
    with anyio.move_on_after(queue_s):
        await limiter.acquire()
        acquired = True  # (no await between: a cancellation cannot land after the token is taken)
    if not acquired:
        raise StarletteHTTPException(
            503,
            f"the planner is busy: no planning thread within {queue_s:g} s (API_PLANNING_QUEUE_S); "
            "retry later",
            headers={"Retry-After": str(RETRY_AFTER_S)},
        )
    try:
        if await request.is_disconnected():  # the client gave up while queued: nothing is planned or stored
            log.info("POST /operations: the client left before its turn to be planned; nothing stored")
            return Response(status_code=499)
        op = await anyio.to_thread.run_sync(submit_operation, ctx, intent)
    finally:
        limiter.release()
    if wait_s is not None:
        op = await anyio.to_thread.run_sync(wait_decided, ctx, op, wait_s)
    response.headers["Location"] = f"/operations/{op.id}"
    if not op.contract_pending:
        response.status_code = 201
    return operation_out(op)


@router.get("/operations", response_model=OperationList, summary="List operations, newest first")
def get_operations(
    ctx: Ctx,
    state: OperationState | None = None,
    owner: str | None = Query(None, max_length=200),
    limit: int = Query(100, ge=1, le=1000),
    offset: int = Query(0, ge=0, le=2**31 - 1),  # bounded: a huge offset overflowed bigint (fuzzing)
) -> Any:
    return OperationList(
        operations=[operation_out(o) for o in list_operations(ctx, state, owner, limit, offset)]
    )


@router.get("/operations/{operation_id}", response_model=OperationOut, summary="One operation")
def get_one(operation_id: UUID, ctx: Ctx) -> Any:
    return operation_out(get_operation(ctx, operation_id))


@router.delete("/operations/{operation_id}", response_model=OperationOut, summary="Cancel; frees its volumes")
def delete_one(
    operation_id: UUID,
    ctx: Ctx,
    principal: Caller,
    ovn: str | None = Query(None, max_length=200, description="the OVN you last saw: 409 when it is stale"),
) -> Any:
    ensure_owner(principal, get_operation(ctx, operation_id).owner)  # 403 for another operator
    return operation_out(cancel_operation(ctx, operation_id, owner=principal.subject, ovn=ovn))


@router.put(
    "/operations/{operation_id}",
    status_code=202,
    response_model=OperationOut,
    summary="Change your operation's intent: re-planned now; the old contract holds until the new commits",
    responses={
        200: {
            "model": OperationOut,
            "description": "decided (with ?wait=true): the new contract, or the change dropped",
        },
        409: {"description": "stale OVN, wrong state, or no route for the change (nothing changes)"},
    },
)
def put_one(
    operation_id: UUID,
    body: OperationChangeIn,
    response: Response,
    ctx: Ctx,
    principal: Caller,
    wait_s: WaitFor,
) -> Any:
    ensure_owner(principal, get_operation(ctx, operation_id).owner)  # 403 for another operator
    change = IntentChange(
        earliest_departure=None if body.earliest_departure is None else body.earliest_departure.timestamp(),
        latest_departure=None if body.latest_departure is None else body.latest_departure.timestamp(),
        cruise_speed_mps=body.cruise_speed_mps,
        altitude_lower_m=body.altitude_lower_m,
        altitude_upper_m=body.altitude_upper_m,
        priority=body.priority,
    )
    op = modify_operation(ctx, operation_id, principal.subject, body.ovn, change)
    if wait_s is not None:
        op = wait_decided(ctx, op, wait_s)
    if not op.contract_pending:
        response.status_code = 200
    return operation_out(op)


@router.get(
    "/operations/{operation_id}/contract",
    summary="The contract: a GeoJSON FeatureCollection of its OVs (footprint, times, altitudes, ellipses)",
    response_class=GeoJSONResponse,
)
def get_contract_route(operation_id: UUID, ctx: Ctx) -> Any:
    op, vols = get_contract(ctx, operation_id)
    body = feature_collection(
        [volume_feature(v, ellipses=True) for v in vols],
        operation_id=str(op.id),
        ovn=op.ovn,
        state=op.state.value,
        time_start=t(vols[0].time_start) if vols else None,
        time_end=t(vols[-1].time_end) if vols else None,
        flight_model=op.flight_model,  # the promise the OVs were made for (app.domain.flight.model)
    )
    return GeoJSONResponse(body)
