"""Repositories: the only doors to the tables. Each works on the unit of work's connection."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any
from uuid import UUID

from shapely.geometry import LineString, Point
from sqlalchemy import (
    Row,
    func,
    insert,
    select,
    text,
    update,
)

from app.adapters.db import tables as t
from app.adapters.db.convert import from_dt, geom, shape, to_dt, trange
from app.adapters.db.keyed import KeyedRepository, Repository, get_row
from app.adapters.db.rows import record, row_values
from app.adapters.db.volume_repository import (  # noqa: F401 (re-exported: the volumes' door)
    VolumeRepository,
    query_4d_statement,
    volume_conditions,
    volume_record,
    volume_records,
)
from app.observability import context as log_context
from app.services.records.airspace import AirspaceState, ConstraintRecord, StoredAirspace
from app.services.records.operations import (
    JobStage,
    JobStatus,
    OperationRecord,
    OperationState,
    RouteRecord,
)


def _sql_list(states: list[OperationState]) -> str:
    return ", ".join(f"'{s.value}'" for s in states)


_LIVE_SQL = _sql_list([s for s in OperationState if s.live])
_WAITING_SQL = _sql_list([OperationState.PLANNED, OperationState.ACCEPTED])
_FLYING_SQL = _sql_list([s for s in OperationState if s.in_flight])


class StateRepository(Repository):
    """The airspace lock and the change sequence (table ``airspace_state``, one row)."""

    def lock(self) -> AirspaceState:
        """Take the airspace lock (row lock until commit) and read the sequence."""
        row = self.conn.execute(
            select(t.airspace_state).where(t.airspace_state.c.id == 1).with_for_update()
        ).one()
        return AirspaceState(row.seq, row.airspace_version, row.airspace_id)

    def peek(self) -> AirspaceState:
        """Read the state without locking (for read-only use cases)."""
        row = self.conn.execute(select(t.airspace_state).where(t.airspace_state.c.id == 1)).one()
        return AirspaceState(row.seq, row.airspace_version, row.airspace_id)

    def bump(self, new_airspace_id: int | None = None) -> int:
        """Advance the sequence (caller holds the lock); with an airspace id, also the airspace version."""
        values: dict[str, Any] = {"seq": t.airspace_state.c.seq + 1, "updated_at": func.now()}
        if new_airspace_id is not None:
            values["airspace_id"] = new_airspace_id
            values["airspace_version"] = t.airspace_state.c.airspace_version + 1
        return int(
            self.conn.execute(
                update(t.airspace_state)
                .where(t.airspace_state.c.id == 1)
                .values(**values)
                .returning(t.airspace_state.c.seq)
            ).scalar_one()
        )


class AirspaceRepository(Repository):
    def add(self, scenario: dict[str, Any], airspace: Any, clearance_m: float) -> int:
        """Store a parsed :class:`app.domain.airspace.Airspace` and its source document."""
        airspace_id = int(
            self.conn.execute(
                insert(t.airspaces)
                .values(
                    name=airspace.name,
                    description=airspace.description,
                    scenario=scenario,
                    clearance_m=clearance_m,
                    bounds=geom(airspace.bounds_wgs84),
                )
                .returning(t.airspaces.c.id)
            ).scalar_one()
        )
        if airspace.nfzs:
            self.conn.execute(
                insert(t.nfzs),
                [
                    {
                        "airspace_id": airspace_id,
                        "nfz_id": z.id,
                        "name": z.name,
                        "polygon": geom(z.polygon_wgs84),
                        "altitude_lower_m": z.altitude_lower_m,
                        "altitude_upper_m": z.altitude_upper_m,
                        "during": None
                        if z.is_static
                        else trange(
                            z.time_start if z.time_start is not None else -62135596800.0,
                            z.time_end if z.time_end is not None else 253402300799.0,
                        ),
                    }
                    for z in airspace.nfzs
                ],
            )
        if airspace.vertiports:
            self.conn.execute(
                insert(t.vertiports),
                [
                    {
                        "airspace_id": airspace_id,
                        "vertiport_id": v.id,
                        "name": v.name,
                        "location": geom(Point(v.lon, v.lat)),
                    }
                    for v in airspace.vertiports.values()
                ],
            )
        return airspace_id

    def get(self, airspace_id: int) -> StoredAirspace | None:
        row = self.conn.execute(select(t.airspaces).where(t.airspaces.c.id == airspace_id)).one_or_none()
        if row is None:
            return None
        return StoredAirspace(
            row.id, row.name, row.scenario, row.clearance_m, from_dt(row.imported_at) or 0.0
        )


class ConstraintRepository(Repository):
    def add(self, rec: ConstraintRecord) -> None:
        values = row_values(rec, t.constraints)
        for server_side in ("created_at", "deleted_at"):  # the database's clock
            values.pop(server_side, None)
        self.conn.execute(insert(t.constraints).values(**values))

    def delete(self, constraint_id: UUID, seq: int) -> bool:
        result = self.conn.execute(
            update(t.constraints)
            .where(t.constraints.c.id == constraint_id, t.constraints.c.deleted_at.is_(None))
            .values(deleted_at=func.now(), seq=seq)
        )
        return result.rowcount == 1

    def get(self, constraint_id: UUID) -> ConstraintRecord | None:
        row = get_row(self.conn, t.constraints, constraint_id)
        return None if row is None else _constraint(row)

    def active(self) -> list[ConstraintRecord]:
        rows = self.conn.execute(
            select(t.constraints)
            .where(t.constraints.c.deleted_at.is_(None))
            .order_by(t.constraints.c.created_at)
        )
        return [_constraint(r) for r in rows]

    def changed_since(self, seq: int) -> list[ConstraintRecord]:
        rows = self.conn.execute(select(t.constraints).where(t.constraints.c.seq > seq))
        return [_constraint(r) for r in rows]


def _constraint(row: Row) -> ConstraintRecord:
    return record(ConstraintRecord, row)


class OperationRepository(KeyedRepository[OperationRecord]):
    table = t.operations

    def to_record(self, row: Row) -> OperationRecord:
        return _operation(row)

    def add(self, rec: OperationRecord) -> None:
        values = _operation_values(rec)
        values.pop("updated_at")  # the database's clock
        self.conn.execute(insert(t.operations).values(**values))

    def save(self, rec: OperationRecord) -> None:
        values = _operation_values(rec)
        values.pop("id")
        values.pop("created_at")
        values["updated_at"] = func.now()
        self.conn.execute(update(t.operations).where(t.operations.c.id == rec.id).values(**values))

    def set_job(self, operation_id: UUID, job_id: int) -> None:
        self.conn.execute(
            update(t.operations)
            .where(t.operations.c.id == operation_id)
            .values(job_id=job_id, job_stage=JobStage.QUEUED.value)
        )

    def set_stage(self, operation_id: UUID, stage: JobStage, progress: int) -> None:
        """Progress report of the contract job (no sequence bump: planning does not read it)."""
        self.conn.execute(
            update(t.operations)
            .where(t.operations.c.id == operation_id)
            .values(job_stage=JobStage(stage).value, job_progress=progress)
        )

    def page(
        self, state: OperationState | None = None, owner: str | None = None, limit: int = 100, offset: int = 0
    ) -> list[OperationRecord]:
        q = select(t.operations).order_by(t.operations.c.created_at.desc()).limit(limit).offset(offset)
        if state is not None:
            q = q.where(t.operations.c.state == state.value)
        if owner is not None:
            q = q.where(t.operations.c.owner == owner)
        return [_operation(r) for r in self.conn.execute(q)]

    def changed_since(self, seq: int) -> list[tuple[UUID, OperationState]]:
        rows = self.conn.execute(
            select(t.operations.c.id, t.operations.c.state).where(t.operations.c.seq > seq)
        )
        return [(r.id, OperationState(r.state)) for r in rows]

    def live_ids(self) -> list[UUID]:
        states = [s.value for s in OperationState if s.live]
        return list(
            self.conn.execute(select(t.operations.c.id).where(t.operations.c.state.in_(states))).scalars()
        )

    def past_end(
        self,
        now: float,
        expire_before: float,
        silent_before: float,
        limit: int,
        among: Sequence[UUID] | None = None,
    ) -> list[tuple[UUID, OperationState]]:
        """Live operations to end, oldest end first, in one query served by an index of the live
        operations (``operations_ending_idx`` on ``ends_at``, the end of their last nominal volume, or
        ``operations_state_idx``, as the planner picks; never a scan of the table; POSIX s): Planned or
        Accepted ones whose last volume ended before ``expire_before``, and flights past their end
        (before ``now``) whose last report (or activation) is older than ``silent_before``. ``among``:
        only these operations."""
        # The states are SQL literals, never parameters: under a generic plan (psycopg prepares a
        # statement run 5 times) parameters would hide the partial index's predicate from the planner,
        # which then scans the whole table (2.5 s with a week of history, benchmarks/retention.py).
        rows = self.conn.execute(
            text(
                f"SELECT id, state FROM operations WHERE state IN ({_LIVE_SQL}) "
                "AND ends_at < :now AND ("
                f"(state IN ({_WAITING_SQL}) AND ends_at < :expire_before) OR "
                f"(state IN ({_FLYING_SQL}) "
                "AND coalesce(last_report_at, activated_at, ends_at) < :silent_before)) "
                + ("AND id = ANY(CAST(:among AS uuid[])) " if among is not None else "")
                + "ORDER BY ends_at LIMIT :limit"
            ),
            {
                "now": to_dt(now),
                "expire_before": to_dt(expire_before),
                "silent_before": to_dt(silent_before),
                "limit": limit,
                "among": None if among is None else [str(i) for i in among],
            },
        )
        return [(r.id, OperationState(r.state)) for r in rows]

    def overdue(self, now: float) -> list[UUID]:
        rows = self.conn.execute(
            select(t.operations.c.id).where(
                t.operations.c.state == OperationState.PLANNED.value, t.operations.c.deadline_at < to_dt(now)
            )
        )
        return list(rows.scalars())

    def with_dead_jobs(self) -> list[tuple[UUID, str]]:
        """Planned operations whose job ended without deciding them (failed, cancelled, aborted)."""
        rows = self.conn.execute(
            text(
                "SELECT o.id, j.status::text AS status FROM operations o "
                "JOIN procrastinate_jobs j ON j.id = o.job_id "
                "WHERE o.state = :planned AND j.status IN ('failed', 'cancelled', 'aborted', 'succeeded')"
            ),
            {"planned": OperationState.PLANNED.value},
        )
        return [(r.id, r.status) for r in rows]


def _operation_values(rec: OperationRecord) -> dict[str, Any]:
    route = rec.route
    return row_values(
        rec,
        t.operations,
        origin=geom(Point(*rec.origin_lonlat)),
        destination=geom(Point(*rec.destination_lonlat)),
        route=None if route is None else geom(LineString(route.waypoints_wgs84)),
        route_times=None
        if route is None
        else {"eta": route.eta, "eta_early": route.eta_early, "eta_late": route.eta_late},
        length_m=None if route is None else route.length_m,
    )


def _operation(row: Row) -> OperationRecord:
    route = None
    if row.route is not None and row.route_times is not None:
        times = row.route_times
        route = RouteRecord(
            waypoints_wgs84=[[float(x), float(y)] for x, y in shape(row.route).coords],
            eta=list(times["eta"]),
            eta_early=list(times["eta_early"]),
            eta_late=list(times["eta_late"]),
            departure=from_dt(row.departure) or float(times["eta"][0]),
            length_m=float(row.length_m or 0.0),
            cruise_speed_mps=row.cruise_speed_mps,
        )
    origin, dest = shape(row.origin), shape(row.destination)
    return record(
        OperationRecord,
        row,
        route=route,
        origin_lonlat=(origin.x, origin.y),
        destination_lonlat=(dest.x, dest.y),
    )


class JobRepository(Repository):
    """The procrastinate queue, addressed through its SQL API on *our* connection.

    ``procrastinate_defer_jobs_v1`` is procrastinate's own (versioned) deferral function; calling it in
    the use case's transaction makes "operation stored" and "job enqueued" one atomic fact, and its
    insert trigger NOTIFYs the workers at commit. A job carries the request id it was queued under
    (``args["request_id"]``, when one is bound), so the worker's log lines name the client's request.
    """

    def defer(
        self, task_name: str, queue: str, args: dict[str, Any], lock: str | None = None, priority: int = 0
    ) -> int:
        request_id = log_context.request_id.get()
        if request_id is not None and "request_id" not in args:
            args = {**args, "request_id": request_id}
        job_id = self.conn.execute(
            text(
                "SELECT unnest(procrastinate_defer_jobs_v1(ARRAY[ROW(:queue, :task, :priority, :lock, NULL, "
                "CAST(:args AS jsonb), NULL)::procrastinate_job_to_defer_v1]))"
            ),
            {"queue": queue, "task": task_name, "priority": priority, "lock": lock, "args": json.dumps(args)},
        ).scalar_one()
        return int(job_id)

    def status(self, job_id: int) -> JobStatus | None:
        row = self.conn.execute(
            text(
                "SELECT j.id, j.status::text AS status, j.attempts, o.id AS operation_id, o.job_stage, "
                "o.job_progress, o.state FROM procrastinate_jobs j "
                "LEFT JOIN operations o ON o.job_id = j.id WHERE j.id = :id"
            ),
            {"id": job_id},
        ).one_or_none()
        if row is None:
            return None
        return JobStatus(
            id=row.id,
            status=row.status,
            attempts=row.attempts,
            operation_id=row.operation_id,
            stage=None if row.job_stage is None else JobStage(row.job_stage),
            progress=int(row.job_progress or 0),
            operation_state=None if row.state is None else OperationState(row.state),
        )

    def cancel_pending(self, job_id: int) -> None:
        """Cancel the job if no worker has taken it yet (a running job notices the state itself)."""
        self.conn.execute(
            text("UPDATE procrastinate_jobs SET status = 'cancelled' WHERE id = :id AND status = 'todo'"),
            {"id": job_id},
        )

    def live_workers(self, within_s: float) -> int:
        return int(
            self.conn.execute(
                text(
                    "SELECT count(*) FROM procrastinate_workers "
                    "WHERE last_heartbeat > now() - make_interval(secs => :s)"
                ),
                {"s": within_s},
            ).scalar_one()
        )
