"""The operation in flight: activate, end, telemetry in and out, the operation's event history.

* ``POST /operations/{id}/activate?ovn=…``: Accepted -> Activated inside the activation window
  (``CONFORMANCE_ACTIVATE_BEFORE_S`` before to ``CONFORMANCE_ACTIVATE_AFTER_S`` after the departure).
* ``POST /operations/{id}/end?ovn=…``: -> Ended; its volumes are freed for planning from now on.
* ``POST /operations/{id}/telemetry``: a batch of position reports; the answer is the operation's state
  after the batch. Bad reports: 422 problem+json and nothing stored.
* ``GET /operations/{id}/telemetry?after=…``: the stored reports, oldest first.
* ``GET /operations/{id}/events``: the operation's operator events (history of ``GET /events``).
* ``GET /flights/live``: operations in flight at their newest reported position (the map).

Only the owner may activate, end, post or read telemetry (403 otherwise); a stale OVN or the wrong
state or time gives 409.
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any
from uuid import UUID

from fastapi import APIRouter, Query
from pydantic import AwareDatetime, BaseModel, Field

from app.api.auth import Caller, Principal
from app.api.deps import Ctx
from app.api.errors import PROBLEM_RESPONSES
from app.api.render import operation_out
from app.api.schemas import OperationOut
from app.services.flight import telemetry
from app.services.operations import lifecycle
from app.services.operations.events import event_out, operation_events
from app.services.records.flight import PositionReport
from app.services.records.operations import OperationRecord

router = APIRouter(tags=["flight"], responses=PROBLEM_RESPONSES)

OVN_QUERY = Query(..., min_length=1, max_length=200, description="the operation's current OVN")


def _t(ts: float) -> str:
    return datetime.fromtimestamp(ts, UTC).isoformat().replace("+00:00", "Z")


def _owner(principal: Principal) -> str | None:
    """The caller as owner; None when authentication is off (every operation is the caller's)."""
    from app.api.auth import ANONYMOUS

    return None if principal.subject == ANONYMOUS else principal.subject


class _Position(BaseModel):
    """A report's position and motion: WGS84 lon/lat degrees, altitude metres W84."""

    lon: float
    lat: float
    altitude_m: float = Field(description="metres above the WGS84 ellipsoid")
    ground_speed_mps: float | None = None
    track_deg: float | None = Field(None, description="degrees clockwise from true north")
    accuracy_h_m: float | None = Field(None, description="horizontal accuracy, metres (95 %)")
    accuracy_v_m: float | None = Field(None, description="vertical accuracy, metres (95 %)")


class ReportIn(_Position):
    """One position report as the aircraft sends it."""

    time: AwareDatetime = Field(description="RFC 3339 time of the measurement")


class TelemetryIn(BaseModel):
    reports: list[ReportIn]


class ViolationOut(BaseModel):
    kind: str
    time: str
    detail: str
    metres: float | None = None
    seconds: float | None = None


class TelemetryAnswer(BaseModel):
    """The operation's state after the batch, what was stored, and what the monitor found."""

    operation_id: str
    state: str
    ovn: str
    version: int
    received: int
    stored: int = Field(description="reports stored now (a retried batch stores none again)")
    violations: list[ViolationOut]


class ReportOut(_Position):
    """One stored report and the monitor's verdict on it."""

    time: str
    conforming: bool


class TelemetryList(BaseModel):
    operation_id: str
    state: str
    reports: list[ReportOut]


class LiveFlight(BaseModel):
    operation_id: str
    state: str
    owner: str
    time: str | None
    lon: float | None
    lat: float | None
    altitude_m: float | None
    reason: str | None


class LiveFlights(BaseModel):
    flights: list[LiveFlight]


class EventOut(BaseModel):
    id: int
    operation_id: str | None
    kind: str
    time: str
    payload: dict[str, Any]


class EventList(BaseModel):
    events: list[EventOut]


def _transition(path: str, summary: str, change: Callable[..., OperationRecord]) -> None:
    """``POST /operations/{id}/<path>?ovn=…``: one lifecycle transition of the caller's operation,
    ``change(ctx, operation_id, owner, ovn)``; the answer is the operation."""

    def transition(operation_id: UUID, ctx: Ctx, principal: Caller, ovn: str = OVN_QUERY) -> Any:
        return operation_out(change(ctx, operation_id, _owner(principal), ovn))

    router.add_api_route(
        f"/operations/{{operation_id}}/{path}",
        transition,
        methods=["POST"],
        name=path,
        response_model=OperationOut,
        summary=summary,
    )


_transition(
    "activate",
    "Activate: Accepted -> Activated, inside the activation window around the departure",
    lifecycle.activate,
)
_transition("end", "End the flight: -> Ended; its volumes are freed for planning", lifecycle.end_flight)


@router.post(
    "/operations/{operation_id}/telemetry",
    response_model=TelemetryAnswer,
    summary="Post a batch of position reports; the answer is the operation's state after it",
)
def post_telemetry(operation_id: UUID, body: TelemetryIn, ctx: Ctx, principal: Caller) -> Any:
    reports = [
        PositionReport(time=r.time.timestamp(), **r.model_dump(exclude={"time"})) for r in body.reports
    ]
    res = telemetry.ingest(ctx, operation_id, _owner(principal), reports)
    op = res.operation
    return TelemetryAnswer(
        operation_id=str(op.id),
        state=op.state.value,
        ovn=op.ovn,
        version=op.version,
        received=res.received,
        stored=res.stored,
        violations=[
            ViolationOut(
                kind=v.kind.value, time=_t(v.time), detail=v.detail, metres=v.metres, seconds=v.seconds
            )
            for v in res.violations
        ],
    )


@router.get(
    "/operations/{operation_id}/telemetry",
    response_model=TelemetryList,
    summary="Stored position reports after a time, oldest first",
)
def get_telemetry(
    operation_id: UUID,
    ctx: Ctx,
    principal: Caller,
    after: AwareDatetime | None = Query(None, description="only reports later than this"),
    limit: int = Query(1000, ge=1, le=10_000),
) -> Any:
    op, recs = telemetry.telemetry_after(
        ctx, operation_id, _owner(principal), None if after is None else after.timestamp(), limit
    )
    return TelemetryList(
        operation_id=str(op.id),
        state=op.state.value,
        reports=[ReportOut(**{**vars(r), "time": _t(r.time)}) for r in recs],
    )


@router.get(
    "/operations/{operation_id}/events",
    response_model=EventList,
    summary="The operation's operator events (state changes, conformance alerts), oldest first",
)
def get_operation_events(
    operation_id: UUID,
    ctx: Ctx,
    principal: Caller,
    after: int = Query(0, ge=0, le=2**62, description="only events with a larger id"),
    limit: int = Query(1000, ge=1, le=1000),
) -> Any:
    events = operation_events(ctx, operation_id, _owner(principal), after, limit)
    return EventList(events=[EventOut(**event_out(e)) for e in events])


@router.get(
    "/flights/live",
    response_model=LiveFlights,
    summary="Operations in flight with their newest reported position and state (the map's live layer)",
)
def live_flights(ctx: Ctx) -> Any:
    out = []
    for op, rec, why in telemetry.latest_positions(ctx):
        out.append(
            LiveFlight(
                operation_id=str(op.id),
                state=op.state.value,
                owner=op.owner,
                time=None if rec is None else _t(rec.time),
                lon=None if rec is None else rec.lon,
                lat=None if rec is None else rec.lat,
                altitude_m=None if rec is None else rec.altitude_m,
                reason=why,
            )
        )
    return LiveFlights(flights=out)
