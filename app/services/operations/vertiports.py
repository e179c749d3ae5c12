"""Use cases: the vertiports with their pads, and the pad slots booked at one (committed snapshots).

Slots are visible to everyone: the owner of an operation sees it named, everyone else an anonymous busy
interval (vertiport, pad, movement, times). Times POSIX seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from uuid import UUID

from app.services.context import ServiceContext
from app.services.errors import InvalidInput, NotFound

MAX_SPAN_S = 7 * 86400.0  # the longest slot query (seconds)


@dataclass(frozen=True)
class VertiportPads:
    """A vertiport of the airspace in force: WGS84 position, pads, seconds one movement holds a pad."""

    id: str
    name: str
    lon: float
    lat: float
    pads: int
    movement_s: float


@dataclass(frozen=True)
class SlotView:
    """A booked slot as a caller may see it: ``operation_id`` None unless the caller owns it."""

    vertiport_id: str
    pad: int
    movement: str
    time_start: float
    time_end: float
    kind: str
    operation_id: UUID | None


def list_vertiports(ctx: ServiceContext) -> list[VertiportPads]:
    """Every vertiport of the airspace in force with its pads (404-free: empty before an import)."""
    ctx.presync()
    with ctx.view.mutex:
        if ctx.view.airspace_version is None:
            return []
        airspace = ctx.view.base_airspace
        default = ctx.settings.planning.pad_movement_s
        return [
            VertiportPads(
                v.id, v.name, v.lon, v.lat, v.pads, default if v.movement_s is None else v.movement_s
            )
            for v in sorted(airspace.vertiports.values(), key=lambda v: v.id)
        ]


def vertiport_slots(
    ctx: ServiceContext, vertiport_id: str, time_start: float, time_end: float, caller: str
) -> list[SlotView]:
    """The slots booked at the vertiport over [time_start, time_end); the caller's own named."""
    if not time_end > time_start:
        raise InvalidInput("invalid slot query", ["time_end must be after time_start"])
    if time_end - time_start > MAX_SPAN_S:
        raise InvalidInput(
            "invalid slot query", [f"the time range may span at most {MAX_SPAN_S / 86400:g} days"]
        )
    if not any(v.id == vertiport_id for v in list_vertiports(ctx)):
        raise NotFound(f"vertiport {vertiport_id!r} not found")
    with ctx.uow() as uow:
        booked = uow.pads.between(vertiport_id, time_start, time_end)
    return [
        SlotView(
            b.slot.vertiport_id,
            b.slot.pad,
            b.slot.movement,
            b.slot.start,
            b.slot.end,
            b.kind.value,
            UUID(b.slot.owner) if b.owner == caller else None,
        )
        for b in booked
    ]
