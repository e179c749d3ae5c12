"""/vertiports and /vertiports/{id}/slots: the pads of each vertiport and the take-off and landing slots
booked on them (the caller's own with their operation, everyone else's as anonymous busy intervals)."""

from __future__ import annotations

from typing import Any
from uuid import UUID

from fastapi import APIRouter, Path, Query
from pydantic import AwareDatetime, BaseModel, Field

from app.api.auth import Caller
from app.api.deps import Ctx
from app.api.errors import PROBLEM_RESPONSES
from app.api.schemas import Rfc3339, t
from app.services.operations.vertiports import list_vertiports, vertiport_slots

router = APIRouter(responses=PROBLEM_RESPONSES, tags=["vertiports"])


class VertiportOut(BaseModel):
    id: str
    name: str
    lon: float = Field(description="WGS84 degrees")
    lat: float = Field(description="WGS84 degrees")
    pads: int = Field(description="pads (FATOs): take-offs and landings at once")
    movement_s: float = Field(description="seconds one take-off or landing holds a pad")


class VertiportsOut(BaseModel):
    vertiports: list[VertiportOut]


class SlotOut(BaseModel):
    pad: int = Field(description="1-based pad number")
    movement: str = Field(description="departure (take-off) or arrival (landing)")
    time_start: Rfc3339
    time_end: Rfc3339 = Field(description="exclusive")
    kind: str = Field(description="reservation (planned route) or contract (accepted)")
    operation_id: UUID | None = Field(None, description="the caller's own operation; null: someone else's")


class SlotsOut(BaseModel):
    vertiport_id: str
    pads: int
    movement_s: float
    time_start: Rfc3339
    time_end: Rfc3339
    slots: list[SlotOut]


@router.get("/vertiports", response_model=VertiportsOut, summary="The vertiports in force with their pads")
def get_vertiports(ctx: Ctx) -> Any:
    return VertiportsOut(vertiports=[VertiportOut(**vars(v)) for v in list_vertiports(ctx)])


@router.get(
    "/vertiports/{vertiport_id}/slots",
    response_model=SlotsOut,
    summary="The take-off and landing slots booked at a vertiport over a time range",
)
def get_slots(
    ctx: Ctx,
    principal: Caller,
    vertiport_id: str = Path(..., max_length=200),
    time_start: AwareDatetime = Query(..., description="RFC 3339 with a time zone"),
    time_end: AwareDatetime = Query(..., description="RFC 3339 with a time zone (exclusive)"),
) -> Any:
    t0, t1 = time_start.timestamp(), time_end.timestamp()
    slots = vertiport_slots(ctx, vertiport_id, t0, t1, principal.subject)
    v = next(v for v in list_vertiports(ctx) if v.id == vertiport_id)
    return SlotsOut(
        vertiport_id=vertiport_id,
        pads=v.pads,
        movement_s=v.movement_s,
        time_start=t(t0),
        time_end=t(t1),
        slots=[
            SlotOut(
                pad=s.pad,
                movement=s.movement,
                time_start=t(s.time_start),
                time_end=t(s.time_end),
                kind=s.kind,
                operation_id=s.operation_id,
            )
            for s in slots
        ],
    )
