"""Use cases: temporary constraints (NFZs with a time window) that planning respects from then on.

Creating, changing or deleting one propagates to the operations it meets, in the same transaction
(:mod:`app.services.airspace.changes`); the answer lists them and does not wait for their re-plans.
These hold the airspace lock but read only the base airspace from the view (``ctx.locked(index=False)``):
the propagation is one PostGIS query on the stored volumes, and the planner's in-memory index follows
by sequence number at its next sync.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import replace
from uuid import UUID

from app.services.airspace.changes import Affected, on_constraint
from app.services.context import ServiceContext
from app.services.errors import InvalidInput, NotFound
from app.services.records.airspace import ConstraintRecord, Extent4D


def _check(ctx: ServiceContext, extent: Extent4D) -> None:
    """422 unless ``extent`` is well formed and meets the operational bounds (call under the lock)."""
    problems = extent.problems("polygon")
    if not problems and not ctx.view.base_airspace.bounds_wgs84.intersects(extent.area):
        problems = ["polygon lies entirely outside the operational bounds"]
    if problems:
        raise InvalidInput("invalid constraint", problems)


def add_constraint_and_propagate(
    ctx: ServiceContext, name: str, extent: Extent4D, owner: str = "anonymous"
) -> tuple[ConstraintRecord, list[Affected]]:
    """Store a constraint holding over ``extent`` and propagate it to the operations it meets."""
    with ctx.locked(index=False) as uow:
        _check(ctx, extent)
        rec = ConstraintRecord(
            id=uuid.uuid4(),
            name=name,
            owner=owner,
            polygon=extent.area,
            time_start=extent.time_start,
            time_end=extent.time_end,
            altitude_lower_m=extent.altitude_lower_m,
            altitude_upper_m=extent.altitude_upper_m,
            created_at=time.time(),
            deleted_at=None,
            seq=uow.next_seq(),
        )
        uow.constraints.add(rec)
        affected = on_constraint(uow, ctx, rec, "constraint_created")
    return rec, affected


def change_constraint(
    ctx: ServiceContext, constraint_id: UUID, name: str, extent: Extent4D
) -> tuple[ConstraintRecord, list[Affected]]:
    """Change an active constraint in place (same id) to hold over ``extent``; propagates the change."""
    with ctx.locked(index=False) as uow:
        old = uow.constraints.get(constraint_id)
        if old is None or old.deleted_at is not None:
            raise NotFound(f"constraint {constraint_id} not found")
        _check(ctx, extent)
        rec = replace(old.over(extent), name=name, seq=uow.next_seq())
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
