"""Schema and storage on the real PostGIS: migrations, the 4D GiST index, cross-process coherence."""

from __future__ import annotations

import json
import random
import uuid

from sqlalchemy import event, text

from app.adapters.db.migrate import current_revision, head_revision
from app.adapters.db.uow import UnitOfWork
from app.services.operations.submit import submit_operation
from app.services.records.airspace import Extent4D
from app.services.records.operations import (
    Endpoint,
    Intent,
    OperationState,
    VolumeKind,
    VolumeQuery,
    VolumeRecord,
)
from tests.conftest import make_settings
from tests.timeutil import at

T = at(hours=24)  # a day ahead (POSIX s)


def intent(**kw) -> Intent:
    base = dict(
        origin=Endpoint(vertiport="0"),
        destination=Endpoint(vertiport="2"),
        earliest_departure=T,
        latest_departure=T + 300,
        cruise_speed_mps=15.0,
    )
    return Intent(**{**base, **kw})


def explain(conn, stmt) -> object:
    """EXPLAIN (FORMAT JSON) of a Core statement exactly as the repository sends it."""

    def prefix(conn_, cursor, statement, parameters, context, executemany):
        return "EXPLAIN (FORMAT JSON) " + statement, parameters

    event.listen(conn, "before_cursor_execute", prefix, retval=True)
    try:
        return conn.execute(stmt).cursor.fetchone()[0]
    finally:
        event.remove(conn, "before_cursor_execute", prefix)


def test_migrations_are_at_head_with_extensions(container):
    with container.engine.connect() as conn:
        assert current_revision(conn) == head_revision()
        ext = set(conn.execute(text("SELECT extname FROM pg_extension")).scalars())
    assert {"postgis", "btree_gist"} <= ext


def test_volume_query_uses_the_spatiotemporal_gist_index(container):
    from shapely.geometry import box

    op = submit_operation(container.ctx, intent())
    rng = random.Random(1)
    vols = []
    for k in range(10_000):
        lon, lat = rng.uniform(-77.12, -76.95), rng.uniform(38.81, 38.95)
        t0 = T + rng.uniform(0, 86_400)
        vols.append(
            VolumeRecord(
                operation_id=op.id,
                kind=VolumeKind.CONTRACT,
                ordinal=k,
                footprint=box(lon, lat, lon + 0.002, lat + 0.002),
                time_start=t0,
                time_end=t0 + 60,
                altitude_lower_m=60,
                altitude_upper_m=120,
            )
        )
    with UnitOfWork(container.engine) as uow:
        uow.volumes.replace(op.id, vols, uow.next_seq())
    with container.engine.connect() as conn:
        conn.execute(text("ANALYZE volumes"))
        conn.commit()
        from app.adapters.db.repositories import VolumeRepository

        query = VolumeQuery(
            Extent4D(box(-77.05, 38.88, -77.04, 38.89), T + 3600, T + 3900, 0, 200), tuple(VolumeKind)
        )
        plan = json.dumps(explain(conn, VolumeRepository(conn).query_4d_statement(query)))
        found = VolumeRepository(conn).query_4d(query)
    assert "volumes_4d_gist" in plan, plan
    expected = [
        v
        for v in vols
        if v.time_start < T + 3900
        and v.time_end > T + 3600
        and v.footprint.intersects(box(-77.05, 38.88, -77.04, 38.89))
    ]
    assert sorted(v.ordinal for v in found if v.kind is VolumeKind.CONTRACT) == sorted(
        v.ordinal for v in expected
    )


def test_two_processes_views_stay_coherent_through_the_sequence(fresh_db):
    """Two containers (as two API replicas) plan against each other's committed changes."""
    from app.bootstrap import build
    from app.services.operations.cancel import cancel_operation

    a, b = build(make_settings(fresh_db)), build(make_settings(fresh_db))
    try:
        first = submit_operation(a.ctx, intent(latest_departure=T))
        assert first.state is OperationState.PLANNED
        second = submit_operation(b.ctx, intent(latest_departure=T))
        assert second.state is OperationState.REJECTED or second.route != first.route, (
            "replica b did not see replica a's reservation"
        )
        cancel_operation(a.ctx, first.id)
        if second.state.live:
            cancel_operation(a.ctx, second.id)
        third = submit_operation(b.ctx, intent(latest_departure=T))
        assert third.route == first.route, "replica b did not see replica a's cancellation"
    finally:
        a.close()
        b.close()


def test_unknown_operation_ids_are_not_found(container):
    from app.services.errors import NotFound
    from app.services.operations.queries import get_operation

    try:
        get_operation(container.ctx, uuid.uuid4())
    except NotFound as exc:
        assert "not found" in exc.detail
    else:
        raise AssertionError("expected NotFound")


def test_volumes_prepared_before_the_write_are_stored_as_converted_at_it(container):
    """uow.volumes.prepare converts a contract's rows before the airspace lock; replace() with them
    stores exactly what it stores converting them itself (and the change sequence given at the write)."""
    from shapely.geometry import Polygon

    op = submit_operation(container.ctx, intent())
    vols = [
        VolumeRecord(
            operation_id=op.id,
            kind=VolumeKind.CONTRACT,
            ordinal=k,
            footprint=Polygon([(-77.0 + 0.001 * k, 38.9), (-76.99, 38.9 + 0.0005 * k), (-76.995, 38.91)]),
            time_start=T + 10.123456 * k,
            time_end=T + 10.123456 * k + 31.5,
            altitude_lower_m=30.0 + k,
            altitude_upper_m=120.0,
            ellipses=[{"t": T + k, "z": 2.0, "cov": [[1.0, 0.0], [0.0, 2.0]], "mean": [-77.0, 38.9]}],
        )
        for k in range(1, 6)
    ]

    def stored(prepared: bool) -> list[tuple]:
        with UnitOfWork(container.engine) as uow:
            rows = uow.volumes.prepare(vols) if prepared else None
            seq = uow.next_seq()
            uow.volumes.replace(op.id, vols, seq, rows)
        with UnitOfWork(container.engine) as uow:
            got = uow.volumes.of(op.id)
        with container.engine.connect() as conn:
            seqs = {
                r[0]
                for r in conn.execute(text("SELECT seq FROM volumes WHERE operation_id = :o"), {"o": op.id})
            }
        assert seqs == {seq}
        return [
            (v.ordinal, v.footprint.wkb, v.time_start, v.time_end, v.altitude_lower_m, v.ellipses)
            for v in got
        ]

    assert stored(prepared=True) == stored(prepared=False)
