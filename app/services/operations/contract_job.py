"""Use case run by the worker: simulate and fit the contract outside the lock, commit it under the lock.

The job decides a Planned operation, or an Accepted one with a pending re-plan (an airspace change met
its contract, or its operator changed it: :mod:`app.services.operations.contract_commit`). A stale route
(a change
met it) is re-planned first. The contract is fitted to the intent's altitude band and ends with the
route's corridor. The commit re-checks every OV against every committed contract volume of other
operations (PostGIS narrows the candidates: GiST on footprint and time range, altitude filter; the exact
test is the domain's 4D intersection in the local metric frame) and foreign intents under the F3548
priority rule, and proves it (:func:`app.services.operations.contract_commit.prove`: NFZs and constraints,
corridor, altitude band, route version). A clean, proven contract replaces the operation's volumes
(Accepted). Otherwise it is re-planned with the reason (at most ``PLANNING_MAX_REPLANS`` times), then
Rejected (or, for an operator's change, the change is dropped). A contract simulated for a route
version that was replaced meanwhile is never committed: the stored route is simulated instead.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from uuid import UUID

import shapely
from shapely.geometry.base import BaseGeometry

from app.domain.contracts.assembly import ContractResult
from app.domain.contracts.assembly import generate_contract as fit_contract
from app.domain.contracts.check import summary
from app.domain.contracts.simulation import Simulator
from app.domain.occupancy import Obstacle4D
from app.domain.planning.route import NoRoute, Route
from app.domain.volumes import Contract
from app.services.context import ServiceContext
from app.services.conversions import (
    PREFILTER_MARGIN_DEG,
    contract_records,
    operational_volume,
    route_domain,
)
from app.services.operations import contract_commit as commit
from app.services.operations.layers import op_bands
from app.services.operations.monte_carlo import contract_mode, monte_carlo_settings
from app.services.operations.planning import restore_own, still_clear
from app.services.ports import UnitOfWork
from app.services.records.operations import JobStage, OperationRecord, OperationState, VolumeKind
from app.services.uss.foreign_intents import foreign_conflicts

log = logging.getLogger(__name__)


Areas = list[tuple[str, float, float, float, float]]


def conflict_query(ctx: ServiceContext, contract: Contract) -> tuple[Areas, BaseGeometry]:
    """The commit's prefilter for ``contract`` (pure, so computed before the lock): every OV's WGS84
    footprint buffered by ``PREFILTER_MARGIN_DEG`` with its time range and band (POSIX s, metres), and the
    whole contract's buffered WGS84 extent."""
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
    extent = shapely.box(*shapely.total_bounds([ov.footprint for ov in contract.ovs]))
    return areas, frame.geometry_to_wgs84(extent).buffer(PREFILTER_MARGIN_DEG)


def find_conflicts(
    uow: UnitOfWork,
    ctx: ServiceContext,
    op_id: UUID,
    contract: Contract,
    query: tuple[Areas, BaseGeometry] | None = None,
    after_seq: int | None = None,
    foreign: bool = True,
) -> list[str]:
    """Ids of other operations whose committed contract (or off-nominal) volumes intersect ours in 4D:
    one PostGIS statement for every OV's candidates (GiST, WGS84 prefilter ``query``, from
    :func:`conflict_query` when not given), then the domain's exact 4D test in the local frame; and,
    with ``foreign``, other USSs' intents under the F3548 priority rule. ``after_seq``: only the
    volumes written after that change (the rest were checked before the lock)."""
    frame = ctx.view.base_airspace.frame
    areas, area = conflict_query(ctx, contract) if query is None else query
    kinds = [VolumeKind.CONTRACT.value, VolumeKind.OFF_NOMINAL.value]
    found: set[str] = set()
    meeting = uow.airspace_changes.volumes_meeting_each(
        areas, kinds, exclude_operation=op_id, after_seq=after_seq
    )
    for k, rec in meeting:
        if str(rec.operation_id) not in found and contract.ovs[k].intersects(
            operational_volume(rec, frame, with_ellipses=False)
        ):
            found.add(str(rec.operation_id))
    if foreign and uow.foreign_intents.overlapping(area, contract.time_start, contract.time_end):
        op = uow.operations.get(op_id)  # other USSs' intents, under the F3548 priority rule (issue 5)
        priority = op.priority if op is not None else 0
        allow_same = ctx.settings.uss.allow_same_priority_conflicts
        found.update(foreign_conflicts(uow, frame, contract, priority, allow_same))
    return sorted(found)


def _simulated(
    op: OperationRecord, ctx: ServiceContext, simulator: Simulator, corridor: Sequence[Obstacle4D]
) -> ContractResult:
    """The contract of the operation's stored route, simulated and fitted (outside the lock), ending
    with its reservation ``corridor`` and clipped to it where the fleet lies inside."""
    frame = ctx.view.base_airspace.frame
    assert op.route is not None
    route = route_domain(op.route, frame)
    layers = op_bands(ctx, op)
    mode = contract_mode(ctx.settings, monte_carlo_settings(op, None if layers is None else layers.cruise))
    ctx.metrics.aircraft_simulated(mode.settings.aircraft)
    return fit_contract(
        route,
        frame,
        simulator,
        mode.settings,
        window_s=mode.window_s,
        fit_settings=mode.fit,
        altitude_band=(op.altitude_lower_m, op.altitude_upper_m),
        until=max(p.time_end for p in corridor),
        corridor=corridor,
        along_track_tolerance_m=mode.along_track_tolerance_m,  # the promise the contract states
        layers=layers,  # each OV's band by the layers' rule on its footprint
    )


def _replanned(ctx: ServiceContext, op: OperationRecord, why: str | None) -> OperationState | None:
    """Re-plan ``op`` (its route is stale, or its contract failed the commit check for ``why``: a counted
    re-plan). Returns the final state when this decided it (Rejected: no route), None when the job goes
    on (the caller reads the operation again).

    The search runs without the airspace lock, against the view as last synced (sequence S). Under the
    lock, if the operation still has the route version it was planned from (else nothing is stored):

    * a route is stored only if it passes the planner's own check against everything committed since S
      (:func:`app.services.operations.planning.still_clear`); if something met it, the search is tried again;
    * no route: the operation is rejected. That is the serial outcome of rejecting it at S: a rejection
      only frees airspace, and everything committed since S was planned around its volumes.

    After ``PLANNING_SEARCH_TRIES`` routes met by commits (0: at once), or on a new airspace version each
    time, the search runs under the lock as before (a busy airspace cannot starve the job)."""

    def no_route(exc: NoRoute) -> str:
        return f"{why}; re-plan found no route: {exc.reason}" if why else f"no route: {exc.reason}"

    counted = why is not None
    with ctx.view.mutex:  # the search takes the operation out of this process's index: no one else plans
        for _ in range(ctx.settings.planning.search_tries):
            airspace = ctx.view.airspace_version
            found: Route | NoRoute
            try:
                req, found = commit.replan_route(ctx, op)
            except NoRoute as exc:
                found = exc
            except BaseException:
                ctx.view.invalidate()
                raise
            ctx.presync()  # what committed meanwhile, and the planner for it, before the lock
            ctx.view.planner()
            with ctx.locked() as uow:
                cur = uow.operations.get(op.id, for_update=True)
                if not commit.pending(cur) or cur.route_version != op.route_version:
                    restore_own(ctx, uow, op.id)  # overtaken (changed, decided): nothing stored here
                    return None
                if ctx.view.airspace_version == airspace:
                    if isinstance(found, NoRoute):
                        return commit.fail(uow, ctx, cur, no_route(found))
                    if still_clear(ctx, req, found):
                        commit.store_replan(uow, ctx, cur, found, counted)
                        return None
            log.info("operation %s: a commit met the re-planned route; planning again", op.id)
        with ctx.locked() as uow:
            cur = uow.operations.get(op.id, for_update=True)
            if not commit.pending(cur) or cur.route_version != op.route_version:
                restore_own(ctx, uow, op.id)
                return None
            try:
                commit.replan(uow, ctx, cur, counted=counted)
            except NoRoute as exc:
                return commit.fail(uow, ctx, cur, no_route(exc))
    return None


def generate_contract(
    ctx: ServiceContext, simulator: Simulator, operation_id: UUID, attempt: int = 0
) -> OperationState | None:
    """Decide one operation (Planned, or Accepted with a pending re-plan). Returns its final state, or
    None when there was nothing to do."""
    max_attempts = ctx.settings.worker.max_attempts
    failed: tuple[int, str] | None = None  # (route version, why) of a contract the commit refused
    while True:
        # simulate against the last committed airspace and constraints; the occupancy is read only to
        # re-plan. Not under the view's mutex (a re-plan's search or catch-up may hold it for seconds):
        # a new airspace version is loaded with the mutex taken before a connection, as ctx.presync()
        # does (job threads holding connections while waiting for the mutex starved its holder of one)
        ctx.sync_zones()
        with ctx.uow() as uow:
            op = uow.operations.get(operation_id)
            if not commit.pending(op):
                return None
            if attempt >= max_attempts:
                break
            if failed is not None and failed[0] != op.route_version:
                failed = None  # that route was replaced meanwhile: its failure no longer asks for a re-plan
            if not op.route_stale and failed is None:
                uow.operations.set_stage(operation_id, JobStage.SIMULATING, 10)
                corridor = commit.corridor(uow, ctx, op)
        if op.route_stale or failed is not None:  # a change met the route, or its contract was refused
            t0 = time.perf_counter()
            decided = _replanned(ctx, op, None if failed is None else failed[1])
            ctx.metrics.job_stage(JobStage.REPLANNED.value, time.perf_counter() - t0)
            if decided is not None:
                return decided
            continue
        version, airspace = op.route_version, ctx.view.airspace_version
        t0 = time.perf_counter()
        result = _simulated(op, ctx, simulator, corridor)
        ctx.metrics.job_stage(JobStage.SIMULATING.value, time.perf_counter() - t0)
        log.info(
            "operation %s: contract of %d OVs (route version %d) in %.1f s",
            operation_id,
            len(result.contract.ovs),
            version,
            result.seconds.get("total", 0.0),
        )
        frame = ctx.view.base_airspace.frame  # the contract's local frame: its records and query, unlocked
        query = conflict_query(ctx, result.contract)
        records = contract_records(operation_id, result.contract, frame)
        zoned = ctx.view.zones_at(airspace)  # the zones the proof before the lock is run against
        if zoned is None:
            continue  # a new airspace version (or an invalidated view) meanwhile: from the top
        zones_key, zones = zoned
        with ctx.uow() as uow:  # the committed volumes up to change ``seen``, before the lock
            seen = uow.state.peek().seq
            early = find_conflicts(uow, ctx, operation_id, result.contract, query, foreign=False)
            # against the route version's corridor and the zones as of now: under the lock, the same
            # version and zones give the same proof
            early_proof = commit.proof(uow, ctx, op, result.contract, version, zones, corridor)
            prepared = uow.volumes.prepare(records)  # the rows to write, converted before the lock
        with ctx.locked(index=False, constraints=True) as uow:  # the others' volumes: in PostGIS
            op = uow.operations.get(operation_id, for_update=True)
            if not commit.pending(op):
                return None
            if op.route_version != version or ctx.view.airspace_version != airspace:  # overtaken
                log.info(
                    "operation %s: route version %d (airspace %s) replaced by %d (airspace %s)",
                    operation_id,
                    version,
                    airspace,
                    op.route_version,
                    ctx.view.airspace_version,
                )
                continue  # simulate the stored route (or re-plan a stale one)
            uow.operations.set_stage(operation_id, JobStage.COMMITTING, 90)
            t0 = time.perf_counter()
            # under the lock only what was written since ``seen`` (sequence numbers grow in commit order)
            late = find_conflicts(uow, ctx, operation_id, result.contract, query, after_seq=seen)
            conflicts = sorted(set(early) | set(late))
            if ctx.view.zones_key == zones_key:
                violations = early_proof + commit.pad_violations(uow, ctx, op)
            else:  # a constraint changed meanwhile
                violations = commit.prove(uow, ctx, op, result.contract, version)
            ctx.metrics.job_stage(JobStage.COMMITTING.value, time.perf_counter() - t0)
            if not conflicts and not violations:
                t0 = time.perf_counter()
                commit.accept(uow, ctx, op, result.contract, version, records, prepared)
                ctx.metrics.job_stage("storing", time.perf_counter() - t0)  # its writes, under the lock
                return OperationState.ACCEPTED
            why = "; ".join(
                ([f"contract conflicts with operation(s) {', '.join(conflicts)}"] if conflicts else [])
                + ([summary(violations)] if violations else [])
            )
            if op.replans >= ctx.settings.planning.max_replans:
                return commit.fail(uow, ctx, op, f"{why} after {op.replans} re-plan(s)")
        log.info("operation %s: %s; re-planning", operation_id, why)
        failed = (version, why)
    with ctx.locked(index=False, constraints=True) as uow:
        op = uow.operations.get(operation_id, for_update=True)
        if not commit.pending(op):
            return None
        return commit.fail(
            uow, ctx, op, f"contract generation failed {attempt} time(s) (worker crash or error)"
        )
