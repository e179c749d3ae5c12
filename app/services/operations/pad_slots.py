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

from app.domain.layers import FlightBands
from app.domain.occupancy import OccupancyIndex
from app.domain.pads import DEPARTURE, Ends, PadChooser, PadGate, PadSlot
from app.domain.planning.planner import Planner
from app.domain.planning.route import EtaBand, NoRoute, Route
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


def chooser(
    ctx: ServiceContext,
    planner: Planner,
    occupancy: OccupancyIndex,
    refs: tuple[str | None, str | None],
    ends: Ends,
    cruise_speed_mps: float,
    altitude_band: tuple[float, float],
    layers: FlightBands | None,
    exclude: str | None,
) -> PadChooser | None:
    """The per-slot choice of pads (their places) for a flight between the vertiports ``refs`` (ids,
    None: a lon/lat point) when their pads are spread; None when neither's are (``ends`` stand). Free in
    space is the planner's own test against ``occupancy``; the arrival band is estimated from the exact
    static shortest length."""
    if not (refs[0] or refs[1]):
        return None
    p = planner.params
    band = EtaBand(cruise_speed_mps, p.speed_uncertainty_mps, p.along_track_tolerance_m)
    dest = ends[1]

    def eta(origin: tuple[float, float]) -> tuple[float, float]:
        length = planner.shortest_length(origin, dest)
        return float(band.earliest(length)), float(band.latest(length))

    c = PadChooser(
        ctx.view.pads,
        refs[0],
        refs[1],
        ends,
        planner.place_test(occupancy, altitude_band, layers),
        eta,
        hold_s=(p.window_s or 10.0) + p.window_margin_s,
        exclude=exclude,
    )
    return c if c.active else None


def route_ends(route: Route) -> Ends:
    """A route's end points (local metres), which name its pads when they are spread."""
    xy = route.waypoints
    return (float(xy[0][0]), float(xy[0][1])), (float(xy[-1][0]), float(xy[-1][1]))


def record_ends(ctx: ServiceContext, route: RouteRecord) -> Ends:
    """A stored route's end points in the view's local frame (metres)."""
    frame = ctx.view.base_airspace.frame
    first, last = route.waypoints_wgs84[0], route.waypoints_wgs84[-1]
    return frame.point_to_local(first[0], first[1]), frame.point_to_local(last[0], last[1])


def arrival_band(route: Route | RouteRecord) -> tuple[float, float]:
    """The route's ETA band at its destination (POSIX s)."""
    return float(route.eta_early[-1]), float(route.eta_late[-1])


def assign(
    ctx: ServiceContext, operation_id: UUID, route: Route, origin: str | None, destination: str | None
) -> list[PadSlot] | str:
    """The slots ``route`` would hold now (its own slots ignored), or the reason naming the vertiport."""
    owner = str(operation_id)
    band = arrival_band(route)
    return ctx.view.pads.assign(owner, origin, destination, route.departure, band, owner, route_ends(route))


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
    its reservation slot (on the pad at the route's end point, when the vertiport's pads are spread), or
    a slot another operation overlaps on the same pad."""
    if op.route is None:
        return []
    held = uow.pads.of(op.id, SlotKind.RESERVATION)
    book = ctx.view.pads
    need = book.movements(op.origin_ref, op.destination_ref, op.route.departure, arrival_band(op.route))
    ends = record_ends(ctx, op.route) if need else None
    out = []
    for vid, movement, start, end in need:
        assert ends is not None
        pads = book.pads_at(vid, ends[0] if movement == DEPARTURE else ends[1])
        if not any(
            s.vertiport_id == vid
            and s.movement == movement
            and s.pad in pads
            and s.start <= start + 1e-3
            and s.end >= end - 1e-3
            for s in held
        ):
            out.append(f"its {movement} at vertiport {vid!r} holds no pad slot")
    for s in uow.pads.clashes(op.id):
        out.append(f"pad {s.pad} of vertiport {s.vertiport_id!r} is also booked by operation {s.owner}")
    return out
