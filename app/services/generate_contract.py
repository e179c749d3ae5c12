"""Use case run by the worker: simulate and fit the contract outside the lock, commit it under the lock.

The commit re-checks every OV against every committed contract volume of other operations: PostGIS
narrows the candidates (GiST on footprint and time range, altitude filter), and the exact test is the
domain's 4D intersection in the local metric frame. A clean contract replaces the reservation
(Accepted). A conflicting one is re-planned (at most ``PLANNING_MAX_REPLANS`` times), then Rejected.
"""

from __future__ import annotations

import dataclasses
import logging
from uuid import UUID

from app.domain.contracting import generate_contract as fit_contract
from app.domain.fitting import FitSettings
from app.domain.planning.route import NoRoute
from app.domain.simulation import MonteCarloSettings, Simulator
from app.domain.volumes import Contract
from app.services.context import ServiceContext
from app.services.conversions import (
    PREFILTER_MARGIN_DEG,
    contract_records,
    operational_volume,
    route_domain,
    route_record,
)
from app.services.foreign_intents import foreign_conflicts
from app.services.lifecycle import accept_operation, end_operation, replanned
from app.services.model import JobStage, OperationRecord, OperationState, VolumeKind
from app.services.planning import PlanRequest, plan, reserve
from app.services.ports import UnitOfWork

log = logging.getLogger(__name__)


def monte_carlo_settings(op: OperationRecord) -> MonteCarloSettings:
    """The operation's Monte-Carlo settings (unknown keys are ignored), flown mid-band."""
    names = {f.name for f in dataclasses.fields(MonteCarloSettings)}
    kwargs = {k: v for k, v in op.monte_carlo.items() if k in names and k != "wind"}
    kwargs["aircraft_type"] = op.aircraft_type
    kwargs.setdefault("altitude_m", (op.altitude_lower_m + op.altitude_upper_m) / 2.0)
    return MonteCarloSettings(**kwargs)


def find_conflicts(uow: UnitOfWork, ctx: ServiceContext, op_id: UUID, contract: Contract) -> list[str]:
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
            kinds=[VolumeKind.CONTRACT, VolumeKind.OFF_NOMINAL],
            exclude_operation=op_id,
            limit=10_000,
        )
        for rec in candidates:
            if str(rec.operation_id) not in found and ov.intersects(
                operational_volume(rec, frame, with_ellipses=False)
            ):
                found.add(str(rec.operation_id))
    op = uow.operations.get(op_id)  # other USSs' intents, under the F3548 priority rule (issue 5)
    priority = op.priority if op is not None else 0
    allow_same = ctx.settings.uss.allow_same_priority_conflicts
    found.update(foreign_conflicts(uow, frame, contract, priority, allow_same))
    return sorted(found)


def generate_contract(
    ctx: ServiceContext, simulator: Simulator, operation_id: UUID, attempt: int = 0
) -> OperationState | None:
    """Decide one Planned operation. Returns its final state, or None when there was nothing to do."""
    max_attempts = ctx.settings.worker.max_attempts
    while True:
        with ctx.uow() as uow:
            op = uow.operations.get(operation_id)
            if op is None or op.state is not OperationState.PLANNED:
                return None
            if attempt >= max_attempts:
                break
            uow.operations.set_stage(operation_id, JobStage.SIMULATING, 10)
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
            uow.operations.set_stage(operation_id, JobStage.COMMITTING, 90)
            conflicts = find_conflicts(uow, ctx, operation_id, result.contract)
            if not conflicts:
                seq = uow.next_seq()
                records = contract_records(operation_id, result.contract, frame)
                model = result.contract.flight_model
                fm = None if model is None else model.to_json()
                accept_operation(uow, op, records, seq, ctx.settings.uss, flight_model=fm)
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
            req = PlanRequest.replan_of(op, route)
            try:
                new_route = plan(ctx, req)
            except NoRoute as exc:
                end_operation(
                    uow,
                    op,
                    OperationState.REJECTED,
                    f"contract conflicts with operation(s) {who}; re-plan found no route: {exc.reason}",
                )
                return OperationState.REJECTED
            seq = uow.next_seq()
            uow.volumes.replace(operation_id, reserve(ctx, operation_id, new_route, req.altitude_band), seq)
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
