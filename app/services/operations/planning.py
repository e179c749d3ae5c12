"""Planning a flight against the shared airspace: the one door both use cases use.

``submit_operation`` plans a new intent and ``generate_contract`` re-plans after a commit-time conflict;
both describe the flight as a :class:`PlanRequest` and call :func:`plan` and :func:`reserve` here.
Call :func:`reserve` holding the airspace lock (``ctx.locked()``), so the view is synced to the database.
:func:`plan` may also run against a snapshot without the lock (the contract job's re-plans do): such a
route is stored only if :func:`still_clear` passes under the lock, against the view synced to it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from uuid import UUID

from app.domain.layers import FlightBands
from app.domain.planning.route import NoRoute, Route
from app.domain.planning.schedule import schedule
from app.services.context import ServiceContext
from app.services.conversions import obstacles, reservation_records
from app.services.operations import pad_slots
from app.services.ports import UnitOfWork
from app.services.records.operations import OperationRecord, VolumeRecord


@dataclass(frozen=True)
class PlanRequest:
    """One flight to plan. Endpoints in the local metric frame (metres); times POSIX s; speed m/s;
    altitude band metres W84. ``exclude`` is the occupancy owner to ignore (the operation being
    re-planned, whose own corridor and pad slots must not block it). ``origin_ref`` /
    ``destination_ref``: the vertiport ids of the endpoints (None: a lon/lat point), whose pads the
    flight must find free (:mod:`app.services.operations.pad_slots`). ``layers``: the flight's altitude
    layers (:mod:`app.domain.layers`; ``altitude_band`` is then their envelope), None: one band."""

    origin_xy: tuple[float, float]
    destination_xy: tuple[float, float]
    earliest_departure: float
    latest_departure: float
    cruise_speed_mps: float
    altitude_band: tuple[float, float]
    exclude: str | None = None
    origin_ref: str | None = None
    destination_ref: str | None = None
    layers: FlightBands | None = None

    @classmethod
    def replan_of(cls, op: OperationRecord, route: Route, layers: FlightBands | None = None) -> PlanRequest:
        """The same flight as a stored operation, from its current route's endpoints."""
        xy = route.waypoints
        return cls(
            origin_xy=(float(xy[0][0]), float(xy[0][1])),
            destination_xy=(float(xy[-1][0]), float(xy[-1][1])),
            earliest_departure=op.earliest_departure,
            latest_departure=op.latest_departure,
            cruise_speed_mps=op.cruise_speed_mps,
            altitude_band=(op.altitude_lower_m, op.altitude_upper_m),
            exclude=str(op.id),
            origin_ref=op.origin_ref,
            destination_ref=op.destination_ref,
            layers=layers,
        )


def plan(ctx: ServiceContext, req: PlanRequest) -> Route:
    """The route at the earliest feasible departure in the window, against the current occupancy.

    Raises :class:`~app.domain.planning.route.NoRoute` (with the reason) when no slot works. The
    search's seconds and expansions go to ``ctx.metrics``.
    """
    index = ctx.view.index
    if req.exclude is not None:
        index.remove(req.exclude)
    t0 = time.perf_counter()
    planner = ctx.view.planner()
    refs = (req.origin_ref, req.destination_ref)
    ends = (req.origin_xy, req.destination_xy)
    try:
        route = schedule(
            planner,
            req.origin_xy,
            req.destination_xy,
            req.earliest_departure,
            req.latest_departure,
            req.cruise_speed_mps,
            occupancy=index,
            altitude_band=req.altitude_band,
            step_s=ctx.settings.planning.step_s,
            gate=pad_slots.gate(ctx, req.origin_ref, req.destination_ref, req.exclude),
            layers=req.layers,
            endpoints=pad_slots.chooser(
                ctx,
                planner,
                index,
                refs,
                ends,
                req.cruise_speed_mps,
                req.altitude_band,
                req.layers,
                req.exclude,
            ),
        )
    except NoRoute as exc:
        ctx.metrics.planned(time.perf_counter() - t0, exc.expanded, found=False)
        raise
    ctx.metrics.planned(time.perf_counter() - t0, route.expanded, found=True)
    return route


def still_clear(ctx: ServiceContext, req: PlanRequest, route: Route) -> bool:
    """True when ``route``, planned for ``req`` against an older view, passes the planner's own final
    check against the current one (everything committed since: constraints, NFZs, others' volumes)."""
    index = ctx.view.index
    if req.exclude is not None:
        index.remove(req.exclude)
    pads = pad_slots.gate(ctx, req.origin_ref, req.destination_ref, req.exclude)
    ends = pad_slots.route_ends(route)
    if pads is not None and (
        pads(route.departure, None, ends) or pads(route.departure, pad_slots.arrival_band(route), ends)
    ):
        return False
    return ctx.view.planner().still_clear(route, index, req.altitude_band, req.layers)


def restore_own(ctx: ServiceContext, uow: UnitOfWork, operation_id: UUID) -> None:
    """Put an operation's stored volumes back into the view's index (under the lock), after a
    :func:`plan` that excluded it was dropped without storing anything."""
    owner = str(operation_id)
    op = uow.operations.get(operation_id)
    if op is None or not op.state.live:
        ctx.view.index.remove(owner)
        return
    ctx.view.index.add(owner, obstacles(owner, uow.volumes.of(operation_id), ctx.view.base_airspace.frame))


def reserve(
    ctx: ServiceContext,
    operation_id: UUID,
    route: Route,
    band: tuple[float, float],
    layers: FlightBands | None = None,
) -> list[VolumeRecord]:
    """The route's provisional corridor as records: exactly what the planner's windowed check kept clear
    (with ``layers``, each piece in the band its legs were checked in)."""
    obs = ctx.view.planner().corridor(str(operation_id), route, band, layers)
    return reservation_records(operation_id, obs, ctx.view.base_airspace.frame)
