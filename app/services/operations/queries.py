"""Use cases: read operations, contracts and volumes (no lock: committed snapshots); wait for a decision."""

from __future__ import annotations

from typing import TypeVar
from uuid import UUID

from app.services.context import ServiceContext
from app.services.errors import InvalidInput, NotFound
from app.services.records.operations import (
    JobStatus,
    OperationRecord,
    OperationState,
    VolumeKind,
    VolumeQuery,
    VolumeRecord,
)

MAX_VOLUMES = 10_000
T = TypeVar("T")


def query_volumes(ctx: ServiceContext, q: VolumeQuery) -> list[VolumeRecord]:
    """Everyone's volumes meeting the 4D extent (GiST index on footprint and time range)."""
    problems = q.extent.problems()
    if not 1 <= q.limit <= MAX_VOLUMES:
        problems.append(f"limit must be between 1 and {MAX_VOLUMES}")
    if problems:
        raise InvalidInput("invalid volume query", problems)
    with ctx.uow() as uow:
        return uow.volumes.query_4d(q)


def found(value: T | None, what: str) -> T:
    """``value``, or 404 "``what`` not found" when it is None."""
    if value is None:
        raise NotFound(f"{what} not found")
    return value


def get_operation(ctx: ServiceContext, operation_id: UUID) -> OperationRecord:
    with ctx.uow() as uow:
        return found(uow.operations.get(operation_id), f"operation {operation_id}")


def wait_decided(ctx: ServiceContext, op: OperationRecord, timeout_s: float) -> OperationRecord:
    """The operation once its contract job has nothing left to decide (Accepted with no re-plan pending,
    Rejected, Cancelled, ...), or as it stands after ``timeout_s``."""
    if not op.contract_pending:
        return op
    latest = [op]

    def decided() -> bool:
        latest[0] = get_operation(ctx, op.id)
        return not latest[0].contract_pending

    ctx.wait_decided(str(op.id), decided, timeout_s)
    return latest[0]


def list_operations(
    ctx: ServiceContext, state: OperationState | None, owner: str | None, limit: int, offset: int
) -> list[OperationRecord]:
    with ctx.uow() as uow:
        return uow.operations.page(state=state, owner=owner, limit=limit, offset=offset)


def get_contract(ctx: ServiceContext, operation_id: UUID) -> tuple[OperationRecord, list[VolumeRecord]]:
    """The operation and its contract OVs (404 while it has no contract)."""
    op = get_operation(ctx, operation_id)
    if not op.state.published:
        raise NotFound(f"operation {operation_id} has no contract (state {op.state.value})")
    with ctx.uow() as uow:
        return op, uow.volumes.of(operation_id, VolumeKind.CONTRACT)


def get_job(ctx: ServiceContext, job_id: int) -> JobStatus:
    with ctx.uow() as uow:
        return found(uow.jobs.status(job_id), f"job {job_id}")
