"""Use cases: temporary constraints (NFZs with a time window) that planning respects from then on."""

from __future__ import annotations

import time
import uuid
from uuid import UUID

from shapely.geometry import Polygon

from app.services.context import ServiceContext
from app.services.errors import InvalidInput, NotFound
from app.services.model import ConstraintRecord


def add_constraint(
    ctx: ServiceContext,
    name: str,
    polygon: Polygon,
    time_start: float,
    time_end: float,
    altitude_lower_m: float | None = None,
    altitude_upper_m: float | None = None,
    owner: str = "anonymous",
) -> ConstraintRecord:
    problems = []
    if not polygon.is_valid or polygon.area <= 0:
        problems.append("polygon must be valid with non-zero area")
    if not time_end > time_start:
        problems.append("time_end must be after time_start")
    if altitude_lower_m is not None and altitude_upper_m is not None and altitude_lower_m >= altitude_upper_m:
        problems.append("altitude_lower_m must be below altitude_upper_m")
    if problems:
        raise InvalidInput("invalid constraint", problems)
    with ctx.locked() as uow:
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
    return rec


def list_constraints(ctx: ServiceContext) -> list[ConstraintRecord]:
    with ctx.uow() as uow:
        return uow.constraints.active()


def get_constraint(ctx: ServiceContext, constraint_id: UUID) -> ConstraintRecord:
    with ctx.uow() as uow:
        rec = uow.constraints.get(constraint_id)
    if rec is None or rec.deleted_at is not None:
        raise NotFound(f"constraint {constraint_id} not found")
    return rec


def delete_constraint(ctx: ServiceContext, constraint_id: UUID) -> None:
    with ctx.locked() as uow:
        if not uow.constraints.delete(constraint_id, uow.next_seq()):
            raise NotFound(f"constraint {constraint_id} not found")
