"""An operation's vertiport pad slots: the scheduler's gate, booking with the reservation, the commit check.

A flight from or to a vertiport holds a pad there (:mod:`app.domain.pads`): the take-off over
[departure, departure + movement_s), the landing over its ETA band widened by movement_s. The planner asks
the view's :class:`~app.domain.pads.PadBook` per departure slot (:func:`gate`); the slots are written in the
transaction that stores the route (:func:`book`, kind ``reservation``), become the contract's when it
commits (``uow.pads.promote``) and are freed when the operation ends. The database's exclusion
constraint refuses a double booking whatever the code does. Call these holding the airspace lock.
"""

from __future__ import annotations

from uuid import UUID

from app.domain.pads import PadGate, PadSlot
from app.domain.planning.route import NoRoute, Route
from app.services.context import ServiceContext
from app.services.ports import UnitOfWork
from app.services.records.operations import OperationRecord, RouteRecord
from app.services.records.pads import SlotKind


def gate(
    ctx: ServiceContext, origin: str | None, destination: str | None, exclude: str | None
) -> PadGate | None:
    """The scheduler's pad check for a flight between these vertiport ids (None: no vertiport with pads)."""
    g = PadGate(ctx.view.pads, origin, destination, exclude)
    return g if g.active else None


def arrival_band(route: Route | RouteRecord) -> tuple[float, float]:
    """The route's ETA band at its destination (POSIX s)."""
    return float(route.eta_early[-1]), float(route.eta_late[-1])


def assign(
    ctx: ServiceContext, operation_id: UUID, route: Route, origin: str | None, destination: str | None
) -> list[PadSlot] | str:
    """The slots ``route`` would hold now (its own slots ignored), or the reason naming the vertiport."""
    owner = str(operation_id)
    return ctx.view.pads.assign(owner, origin, destination, route.departure, arrival_band(route), owner)


def book(
    uow: UnitOfWork,
    ctx: ServiceContext,
    operation_id: UUID,
    route: Route,
    origin: str | None,
    destination: str | None,
    seq: int,
) -> list[PadSlot]:
    """Write the route's slots as the operation's reservation slots (replacing any); raises NoRoute naming
    the vertiport when a pad is no longer free."""
    slots = assign(ctx, operation_id, route, origin, destination)
    if isinstance(slots, str):
        raise NoRoute(slots)
    uow.pads.replace(operation_id, slots, SlotKind.RESERVATION, seq)
    return slots


def commit_problems(uow: UnitOfWork, ctx: ServiceContext, op: OperationRecord) -> list[str]:
    """Why the operation's stored route may not commit on its pads (empty: it may): a movement without
    its reservation slot, or a slot another operation overlaps on the same pad."""
    if op.route is None:
        return []
    held = uow.pads.of(op.id, SlotKind.RESERVATION)
    need = ctx.view.pads.movements(
        op.origin_ref, op.destination_ref, op.route.departure, arrival_band(op.route)
    )
    out = []
    for vid, movement, start, end in need:
        if not any(
            s.vertiport_id == vid
            and s.movement == movement
            and s.start <= start + 1e-3
            and s.end >= end - 1e-3
            for s in held
        ):
            out.append(f"its {movement} at vertiport {vid!r} holds no pad slot")
    for s in uow.pads.clashes(op.id):
        out.append(f"pad {s.pad} of vertiport {s.vertiport_id!r} is also booked by operation {s.owner}")
    return out
