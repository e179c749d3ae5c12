"""Use case run by the worker: simulate and fit the contract outside the lock, commit it under the lock.

The job decides a Planned operation, or an Accepted one with a pending re-plan (an airspace change met
its contract, or its operator changed it: :mod:`app.services.contract_commit`). A stale route (a change
met it) is re-planned first. The contract is fitted to the intent's altitude band and ends with the
route's corridor. The commit re-checks every OV against every committed contract volume of other
operations (PostGIS narrows the candidates: GiST on footprint and time range, altitude filter; the exact
test is the domain's 4D intersection in the local metric frame) and foreign intents under the F3548
priority rule, and proves it (:func:`app.services.contract_commit.prove`: NFZs and constraints,
corridor, altitude band, route version). A clean, proven contract replaces the operation's volumes
(Accepted). Otherwise it is re-planned with the reason (at most ``PLANNING_MAX_REPLANS`` times), then
Rejected (or, for an operator's change, the change is dropped). A contract simulated for a route
version that was replaced meanwhile is never committed: the stored route is simulated instead.
"""

from __future__ import annotations

import dataclasses
import logging
from uuid import UUID

import shapely

from app.domain.contract_check import summary
from app.domain.contracting import ContractResult
from app.domain.contracting import generate_contract as fit_contract
from app.domain.fitting import FitSettings
from app.domain.planning.route import NoRoute
from app.domain.simulation import MonteCarloSettings, Simulator
from app.domain.volumes import Contract
from app.services import contract_commit as commit
from app.services.context import ServiceContext
from app.services.conversions import PREFILTER_MARGIN_DEG, operational_volume, route_domain
from app.services.foreign_intents import foreign_conflicts
from app.services.model import JobStage, OperationRecord, OperationState, VolumeKind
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
    """Ids of other operations whose committed contract (or off-nominal) volumes intersect ours in 4D:
    one PostGIS statement for every OV's candidates (GiST, WGS84 prefilter), then the domain's exact 4D
    test in the local frame; and other USSs' intents under the F3548 priority rule."""
    frame = ctx.view.base_airspace.frame
    areas = [
        (
            frame.geometry_to_wgs84(ov.footprint).buffer(PREFILTER_MARGIN_DEG).wkt,
            ov.time_start,
            ov.time_end,
            ov.altitude_lower_m,
            ov.altitude_upper_m,
        )
        for ov in contract.ovs
    ]
    kinds = [VolumeKind.CONTRACT.value, VolumeKind.OFF_NOMINAL.value]
    found: set[str] = set()
    for k, rec in uow.airspace_changes.volumes_meeting_each(areas, kinds, exclude_operation=op_id):
        if str(rec.operation_id) not in found and contract.ovs[k].intersects(
            operational_volume(rec, frame, with_ellipses=False)
        ):
            found.add(str(rec.operation_id))
    extent = shapely.box(*shapely.total_bounds([ov.footprint for ov in contract.ovs]))
    area = frame.geometry_to_wgs84(extent).buffer(PREFILTER_MARGIN_DEG)
    if uow.foreign_intents.overlapping(area, contract.time_start, contract.time_end):  # one query first
        op = uow.operations.get(op_id)  # other USSs' intents, under the F3548 priority rule (issue 5)
        priority = op.priority if op is not None else 0
        allow_same = ctx.settings.uss.allow_same_priority_conflicts
        found.update(foreign_conflicts(uow, frame, contract, priority, allow_same))
    return sorted(found)


def _simulated(
    op: OperationRecord, ctx: ServiceContext, simulator: Simulator, corridor_end: float
) -> ContractResult:
    """The contract of the operation's stored route, simulated and fitted (outside the lock)."""
    frame = ctx.view.base_airspace.frame
    assert op.route is not None
    route = route_domain(op.route, frame)
    planning = ctx.settings.planning
    return fit_contract(
        route,
        frame,
        simulator,
        monte_carlo_settings(op),
        window_s=planning.window_s,
        fit_settings=FitSettings(
            time_margin_s=planning.window_margin_s, footprint_margin_m=planning.footprint_margin_m
        ),
        altitude_band=(op.altitude_lower_m, op.altitude_upper_m),
        until=corridor_end,
        along_track_tolerance_m=planning.along_track_tolerance_m,  # the promise the contract states
    )


def generate_contract(
    ctx: ServiceContext, simulator: Simulator, operation_id: UUID, attempt: int = 0
) -> OperationState | None:
    """Decide one operation (Planned, or Accepted with a pending re-plan). Returns its final state, or
    None when there was nothing to do."""
    max_attempts = ctx.settings.worker.max_attempts
    while True:
        with ctx.uow() as uow:
            op = uow.operations.get(operation_id)
            if not commit.pending(op):
                return None
            if attempt >= max_attempts:
                break
            if not op.route_stale:
                uow.operations.set_stage(operation_id, JobStage.SIMULATING, 10)
                ctx.view.sync(uow, uow.state.peek())
                corridor = commit.corridor(uow, ctx, op)
        if op.route_stale:  # a change met the stored route: re-plan it before simulating anything
            with ctx.locked() as uow:
                op = uow.operations.get(operation_id, for_update=True)
                if commit.pending(op) and op.route_stale:
                    try:
                        commit.replan(uow, ctx, op, counted=False)
                    except NoRoute as exc:
                        return commit.fail(uow, ctx, op, f"no route: {exc.reason}")
            continue
        version = op.route_version
        result = _simulated(op, ctx, simulator, max(p.time_end for p in corridor))
        log.info(
            "operation %s: contract of %d OVs (route version %d) in %.1f s",
            operation_id,
            len(result.contract.ovs),
            version,
            result.seconds.get("total", 0.0),
        )
        with ctx.locked() as uow:
            op = uow.operations.get(operation_id, for_update=True)
            if not commit.pending(op):
                return None
            if op.route_version != version:  # overtaken: simulate the stored route (or re-plan a stale one)
                log.info(
                    "operation %s: route version %d replaced by %d", operation_id, version, op.route_version
                )
                continue
            uow.operations.set_stage(operation_id, JobStage.COMMITTING, 90)
            conflicts = find_conflicts(uow, ctx, operation_id, result.contract)
            violations = commit.prove(uow, ctx, op, result.contract, version)
            if not conflicts and not violations:
                commit.accept(uow, ctx, op, result.contract, version)
                return OperationState.ACCEPTED
            why = "; ".join(
                ([f"contract conflicts with operation(s) {', '.join(conflicts)}"] if conflicts else [])
                + ([summary(violations)] if violations else [])
            )
            if op.replans >= ctx.settings.planning.max_replans:
                return commit.fail(uow, ctx, op, f"{why} after {op.replans} re-plan(s)")
            try:
                commit.replan(uow, ctx, op, counted=True)
            except NoRoute as exc:
                return commit.fail(uow, ctx, op, f"{why}; re-plan found no route: {exc.reason}")
            log.info("operation %s: %s; re-planned", operation_id, why)
    with ctx.locked() as uow:
        op = uow.operations.get(operation_id, for_update=True)
        if not commit.pending(op):
            return None
        return commit.fail(
            uow, ctx, op, f"contract generation failed {attempt} time(s) (worker crash or error)"
        )
