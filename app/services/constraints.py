"""Use cases: temporary constraints (NFZs with a time window) that planning respects from then on.

Creating, changing or deleting one propagates to the operations it meets, in the same transaction
(:mod:`app.services.airspace_changes`); the answer lists them and does not wait for their re-plans.
These hold the airspace lock but read only the base airspace from the view (``ctx.locked(index=False)``):
the propagation is one PostGIS query on the stored volumes, and the planner's in-memory index follows
by sequence number at its next sync.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import replace
from uuid import UUID

from shapely.geometry import Polygon

from app.services.airspace_changes import Affected, on_constraint
from app.services.context import ServiceContext
from app.services.errors import InvalidInput, NotFound
from app.services.model import ConstraintRecord


def _problems(polygon: Polygon, time_start: float, time_end: float, lo: float | None, hi: float | None):
    problems = []
    if not polygon.is_valid or polygon.area <= 0:
        problems.append("polygon must be valid with non-zero area")
    if not time_end > time_start:
        problems.append("time_end must be after time_start")
    if lo is not None and hi is not None and lo >= hi:
        problems.append("altitude_lower_m must be below altitude_upper_m")
    return problems


def add_constraint_and_propagate(
    ctx: ServiceContext,
    name: str,
    polygon: Polygon,
    time_start: float,
    time_end: float,
    altitude_lower_m: float | None = None,
    altitude_upper_m: float | None = None,
    owner: str = "anonymous",
) -> tuple[ConstraintRecord, list[Affected]]:
    """Store a constraint (WGS84 polygon, POSIX s, metres W84) and the operations it meets."""
    problems = _problems(polygon, time_start, time_end, altitude_lower_m, altitude_upper_m)
    if problems:
        raise InvalidInput("invalid constraint", problems)
    with ctx.locked(index=False) as uow:
        if not ctx.view.base_airspace.bounds_wgs84.intersects(polygon):
            raise InvalidInput("invalid constraint", ["polygon lies entirely outside the operational bounds"])
        rec = ConstraintRecord(
            id=uuid.uuid4(),
            name=name,
            owner=owner,
            polygon=polygon,
            time_start=time_start,
            time_end=time_end,
            altitude_lower_m=altitude_lower_m,
            altitude_upper_m=altitude_upper_m,
            created_at=time.time(),
            deleted_at=None,
            seq=uow.next_seq(),
        )
        uow.constraints.add(rec)
        affected = on_constraint(uow, ctx, rec, "constraint_created")
    return rec, affected


def change_constraint(
    ctx: ServiceContext,
    constraint_id: UUID,
    name: str,
    polygon: Polygon,
    time_start: float,
    time_end: float,
    altitude_lower_m: float | None = None,
    altitude_upper_m: float | None = None,
) -> tuple[ConstraintRecord, list[Affected]]:
    """Change an active constraint in place (same id); propagates its new extent."""
    problems = _problems(polygon, time_start, time_end, altitude_lower_m, altitude_upper_m)
    if problems:
        raise InvalidInput("invalid constraint", problems)
    with ctx.locked(index=False) as uow:
        old = uow.constraints.get(constraint_id)
        if old is None or old.deleted_at is not None:
            raise NotFound(f"constraint {constraint_id} not found")
        if not ctx.view.base_airspace.bounds_wgs84.intersects(polygon):
            raise InvalidInput("invalid constraint", ["polygon lies entirely outside the operational bounds"])
        rec = replace(
            old,
            name=name,
            polygon=polygon,
            time_start=time_start,
            time_end=time_end,
            altitude_lower_m=altitude_lower_m,
            altitude_upper_m=altitude_upper_m,
            seq=uow.next_seq(),
        )
        uow.airspace_changes.update_constraint(rec)
        affected = on_constraint(uow, ctx, rec, "constraint_changed")
    return rec, affected


def list_constraints(ctx: ServiceContext) -> list[ConstraintRecord]:
    with ctx.uow() as uow:
        return uow.constraints.active()


def get_constraint(ctx: ServiceContext, constraint_id: UUID) -> ConstraintRecord:
    with ctx.uow() as uow:
        rec = uow.constraints.get(constraint_id)
    if rec is None or rec.deleted_at is not None:
        raise NotFound(f"constraint {constraint_id} not found")
    return rec


def delete_constraint(ctx: ServiceContext, constraint_id: UUID) -> list[Affected]:
    """Delete a constraint; lists the operations it still met (nothing is invalidated by a deletion)."""
    with ctx.locked(index=False) as uow:
        rec = uow.constraints.get(constraint_id)
        if rec is None or not uow.constraints.delete(constraint_id, uow.next_seq()):
            raise NotFound(f"constraint {constraint_id} not found")
        return on_constraint(uow, ctx, rec, "constraint_deleted")
