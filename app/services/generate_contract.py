"""Use case run by the worker: simulate and fit the contract outside the lock, commit it under the lock.

The commit re-checks every OV against every committed contract volume of other operations: PostGIS
narrows the candidates (GiST on footprint and time range, altitude filter), and the exact test is the
domain's 4D intersection in the local metric frame. A clean contract replaces the reservation
(Accepted). A conflicting one is re-planned (at most ``PLANNING_MAX_REPLANS`` times), then Rejected.
"""

from __future__ import annotations

import logging
from typing import Any
from uuid import UUID

from app.services.context import ServiceContext
from app.services.conversions import contract_records, operational_volume, route_domain, route_record
from app.services.lifecycle import accept_operation, end_operation, replanned
from app.services.model import OperationRecord, OperationState, VolumeKind
from app.services.submit_operation import plan_route, reservation
from app.services.uss import foreign_conflicts

log = logging.getLogger(__name__)

# A prefilter margin around footprints in degrees (~1 m), so PostGIS's planar lon/lat test can only
# over-select; the exact decision is made in the local metric frame.
PREFILTER_MARGIN_DEG = 1e-5


def monte_carlo_settings(op: OperationRecord) -> Any:
    """The operation's Monte-Carlo settings (unknown keys are ignored), flown mid-band."""
    import dataclasses

    from app.domain.simulation import MonteCarloSettings

    names = {f.name for f in dataclasses.fields(MonteCarloSettings)}
    kwargs = {k: v for k, v in op.monte_carlo.items() if k in names and k != "wind"}
    kwargs["aircraft_type"] = op.aircraft_type
    kwargs.setdefault("altitude_m", (op.altitude_lower_m + op.altitude_upper_m) / 2.0)
    return MonteCarloSettings(**kwargs)


def find_conflicts(uow: Any, ctx: ServiceContext, op_id: UUID, contract: Any) -> list[str]:
    """Ids of other operations whose committed contract volumes intersect ours in 4D."""
    frame = ctx.view.base_airspace.frame
    found: set[str] = set()
    for ov in contract.ovs:
        area = frame.geometry_to_wgs84(ov.footprint).buffer(PREFILTER_MARGIN_DEG)
        candidates = uow.volumes.query_4d(
            area,
            ov.time_start,
            ov.time_end,
            ov.altitude_lower_m,
            ov.altitude_upper_m,
            kinds=[VolumeKind.CONTRACT],
            exclude_operation=op_id,
            limit=10_000,
        )
        for rec in candidates:
            if str(rec.operation_id) not in found and ov.intersects(
                operational_volume(rec, frame, with_ellipses=False)
            ):
                found.add(str(rec.operation_id))
    op = uow.operations.get(op_id)  # other USSs' intents, under the F3548 priority rule (issue 5)
    found.update(foreign_conflicts(uow, frame, contract, op.priority if op is not None else 0))
    return sorted(found)


def generate_contract(
    ctx: ServiceContext, simulator: Any, operation_id: UUID, attempt: int = 0
) -> OperationState | None:
    """Decide one Planned operation. Returns its final state, or None when there was nothing to do."""
    from app.domain.contracting import generate_contract as fit_contract
    from app.domain.fitting import FitSettings
    from app.domain.planning.route import NoRoute

    max_attempts = ctx.settings.worker.max_attempts
    while True:
        with ctx.uow() as uow:
            op = uow.operations.get(operation_id)
            if op is None or op.state is not OperationState.PLANNED:
                return None
            if attempt >= max_attempts:
                break
            uow.operations.set_stage(operation_id, "simulating", 10)
            ctx.view.sync(uow, uow.state.peek())
            frame = ctx.view.base_airspace.frame
        assert op.route is not None
        route = route_domain(op.route, frame)
        planning = ctx.settings.planning
        result = fit_contract(
            route,
            frame,
            simulator,
            monte_carlo_settings(op),
            window_s=planning.window_s,
            fit_settings=FitSettings(
                time_margin_s=planning.window_margin_s, footprint_margin_m=planning.footprint_margin_m
            ),
        )
        log.info(
            "operation %s: contract of %d OVs in %.1f s",
            operation_id,
            len(result.contract.ovs),
            result.seconds.get("total", 0.0),
        )
        with ctx.locked() as uow:
            op = uow.operations.get(operation_id, for_update=True)
            if op is None or op.state is not OperationState.PLANNED:
                return None
            uow.operations.set_stage(operation_id, "committing", 90)
            conflicts = find_conflicts(uow, ctx, operation_id, result.contract)
            if not conflicts:
                seq = uow.next_seq()
                accept_operation(uow, op, contract_records(operation_id, result.contract, frame), seq)
                return OperationState.ACCEPTED
            who = ", ".join(conflicts)
            if op.replans >= ctx.settings.planning.max_replans:
                end_operation(
                    uow,
                    op,
                    OperationState.REJECTED,
                    f"contract conflicts with operation(s) {who} after {op.replans} re-plan(s)",
                )
                return OperationState.REJECTED
            xy = route.waypoints
            plan_in = {
                "earliest": op.earliest_departure,
                "latest": op.latest_departure,
                "speed": op.cruise_speed_mps,
                "band": (op.altitude_lower_m, op.altitude_upper_m),
            }
            try:
                new_route = plan_route(ctx, tuple(xy[0]), tuple(xy[-1]), plan_in, exclude=str(operation_id))
            except NoRoute as exc:
                end_operation(
                    uow,
                    op,
                    OperationState.REJECTED,
                    f"contract conflicts with operation(s) {who}; re-plan found no route: {exc.reason}",
                )
                return OperationState.REJECTED
            seq = uow.next_seq()
            band = (op.altitude_lower_m, op.altitude_upper_m)
            uow.volumes.replace(operation_id, reservation(ctx, operation_id, new_route, band), seq)
            uow.operations.save(replanned(op, route_record(new_route, frame), seq))
            log.info("operation %s: conflict with %s, re-planned", operation_id, who)
    with ctx.locked() as uow:
        op = uow.operations.get(operation_id, for_update=True)
        if op is None or op.state is not OperationState.PLANNED:
            return None
        end_operation(
            uow,
            op,
            OperationState.REJECTED,
            f"contract generation failed {attempt} time(s) (worker crash or error)",
        )
        return OperationState.REJECTED
