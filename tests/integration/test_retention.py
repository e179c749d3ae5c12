"""Nothing lives for ever (real PostGIS): operations that expire, flights silent past their end, the
subscribers' deletion notice, partitions dropped by retention, a rebuild that skips what ended.

Operations are submitted through the service (route and reservation planned) and accepted through the
lifecycle with hand-made contract volumes whose times are relative to now, so that their end is
seconds away; the janitor's use case is called directly (a worker calls it every
``WORKER_JANITOR_INTERVAL_S``).
"""

from __future__ import annotations

import time
import uuid
from dataclasses import replace

import pytest
from fastapi.testclient import TestClient
from shapely.geometry import box
from sqlalchemy import text

from app.adapters.db.partitions import partition_name, partitions
from app.bootstrap import build, maintain_partitions
from app.services.airspace_view import AirspaceView
from app.services.flight.past_end import end_past_their_end
from app.services.operations.lifecycle import accept_operation, publish_flight_state
from app.services.operations.submit import submit_operation
from app.services.records.flight import FlightStatus
from app.services.records.operations import (
    Endpoint,
    Intent,
    OperationRecord,
    OperationState,
    SubscriptionRecord,
    VolumeKind,
    VolumeRecord,
)
from app.settings import (
    ConformanceSettings,
    DatabaseSettings,
    OperationsSettings,
    RetentionSettings,
    Settings,
)
from tests.timeutil import at

pytestmark = pytest.mark.db

DAY = 86400.0
FOOTPRINT = box(-77.04, 38.88, -77.03, 38.89)  # WGS84, inside the DC airspace


@pytest.fixture
def svc(fresh_db):
    """A container with a short expiry (1 s), a short end-of-flight silence (3 s), 7 days' retention."""
    settings = Settings(
        database=DatabaseSettings(url=fresh_db),
        operations=OperationsSettings(expire_after_s=1.0),
        conformance=ConformanceSettings(end_silent_after_s=3.0),
        retention=RetentionSettings(days=7.0),
    )
    c = build(settings)
    yield c
    c.close()


def accepted(c, t0: float, t1: float, owner: str = "alice", relative: bool = False) -> OperationRecord:
    """An Accepted operation whose one contract volume spans [t0, t1) (POSIX s) over FOOTPRINT
    (``relative``: seconds from the acceptance)."""
    dep = at(hours=24)
    intent = Intent(
        origin=Endpoint(vertiport="0"),
        destination=Endpoint(vertiport="2"),
        earliest_departure=dep,
        latest_departure=dep + 300,
        cruise_speed_mps=15.0,
        owner=owner,
    )
    op = submit_operation(c.ctx, intent)
    now = time.time() if relative else 0.0
    vols = [contract(op.id, 0, now + t0, now + t1)]
    with c.ctx.locked() as uow:
        current = uow.operations.get(op.id, for_update=True)
        assert current is not None
        return accept_operation(uow, current, vols, uow.next_seq(), c.settings.uss)


def contract(op_id: uuid.UUID, ordinal: int, t0: float, t1: float) -> VolumeRecord:
    return VolumeRecord(
        operation_id=op_id,
        kind=VolumeKind.CONTRACT,
        ordinal=ordinal,
        footprint=FOOTPRINT,
        time_start=t0,
        time_end=t1,
        altitude_lower_m=60.0,
        altitude_upper_m=120.0,
    )


def state_of(c, op_id: uuid.UUID) -> OperationRecord:
    with c.ctx.uow() as uow:
        op = uow.operations.get(op_id)
    assert op is not None
    return op


def volumes_ids(client: TestClient) -> set[str]:
    r = client.get("/volumes", params={"bbox": "-77.1,38.85,-77.0,38.92"})
    assert r.status_code == 200, r.text
    return {f["properties"]["operation_id"] for f in r.json()["features"]}


def test_an_accepted_operation_expires_seconds_after_its_last_volume(svc):
    from app.api.app import create_app

    op = accepted(svc, -60.0, 5.0, relative=True)
    with svc.ctx.uow() as uow:
        end = max(v.time_end for v in uow.volumes.of(op.id))
    with TestClient(create_app(container=svc)) as client:
        assert end_past_their_end(svc.ctx) == {"expired": 0, "silent_ended": 0}  # its volume still runs
        assert str(op.id) in volumes_ids(client)
        assert client.get(f"/uss/v1/operational_intents/{op.id}").status_code == 200
        while time.time() < end + 1.0 + 0.2:  # the volume's end + OPERATIONS_EXPIRE_AFTER_S
            time.sleep(0.2)
        assert end_past_their_end(svc.ctx) == {"expired": 1, "silent_ended": 0}
        ended = state_of(svc, op.id)
        assert ended.state is OperationState.ENDED and ended.rejection_reason == "expired"
        assert ended.version == op.version + 1 and ended.ovn != op.ovn
        assert str(op.id) not in volumes_ids(client)
        assert client.get(f"/uss/v1/operational_intents/{op.id}").status_code == 404
        got = client.get(f"/operations/{op.id}")  # the operations table still answers
        assert got.status_code == 200 and got.json()["state"] == "Ended"
    with svc.ctx.uow() as uow:
        events = uow.events.of_operation(op.id)
        assert str(op.id) not in {str(i) for i in uow.operations.live_ids()}
    assert [(e.kind, e.payload) for e in events][-1] == (
        "state",
        {"from": "Accepted", "to": "Ended", "reason": "expired"},
    )
    # every process's occupancy index lets it go (the change sequence)
    with svc.ctx.locked():
        assert str(op.id) not in svc.ctx.view.index.owners()
    assert end_past_their_end(svc.ctx) == {"expired": 0, "silent_ended": 0}


def test_a_planned_operation_past_its_reservation_expires_too(svc):
    now = time.time()
    op = accepted(svc, now - 60.0, now - 30.0)
    with svc.ctx.locked() as uow:  # back to Planned with that volume as its reservation
        seq = uow.next_seq()
        uow.volumes.replace(
            op.id, [replace(contract(op.id, 0, now - 60, now - 30), kind=VolumeKind.RESERVATION)], seq
        )
        uow.operations.save(replace(op, state=OperationState.PLANNED, seq=seq))
    assert end_past_their_end(svc.ctx)["expired"] == 1
    assert state_of(svc, op.id).state is OperationState.ENDED


def fly(c, op: OperationRecord, last_report_at: float | None) -> OperationRecord:
    """``op`` Activated (as by its operator), its last report at ``last_report_at``."""
    with c.ctx.locked() as uow:
        current = uow.operations.get(op.id, for_update=True)
        assert current is not None
        uow.flight.save(op.id, FlightStatus(activated_at=time.time() - 600, last_report_at=last_report_at))
        return publish_flight_state(uow, current, OperationState.ACTIVATED, c.settings.uss, "activated")


def test_a_flight_silent_past_its_contract_is_ended_and_one_that_reports_is_not(svc):
    now = time.time()
    reporting = fly(svc, accepted(svc, now - 600, now - 60), last_report_at=now - 1.0)
    silent = fly(svc, accepted(svc, now - 600, now - 60), last_report_at=now - 10.0)
    early = fly(svc, accepted(svc, now - 600, now + 600), last_report_at=now - 100.0)  # contract still runs
    got = end_past_their_end(svc.ctx, now=now)
    assert got == {"expired": 0, "silent_ended": 1}
    assert state_of(svc, reporting.id).state is OperationState.ACTIVATED  # never cut short while it reports
    assert state_of(svc, early.id).state is OperationState.ACTIVATED  # the gap monitor's, not ours
    ended = state_of(svc, silent.id)
    assert ended.state is OperationState.ENDED
    assert ended.rejection_reason is not None and "after the end of its contract" in ended.rejection_reason
    with svc.ctx.uow() as uow:
        status = uow.flight.get(silent.id)
        last = uow.events.of_operation(silent.id)[-1]
    assert status is not None and status.ended_at is not None
    assert last.kind == "state" and last.payload["to"] == "Ended" and last.payload["from"] == "Activated"
    # the reporting flight falls silent: ended once CONFORMANCE_END_SILENT_AFTER_S has passed
    assert end_past_their_end(svc.ctx, now=now + 1.5) == {"expired": 0, "silent_ended": 0}
    assert end_past_their_end(svc.ctx, now=now + 2.5) == {"expired": 0, "silent_ended": 1}
    assert state_of(svc, reporting.id).state is OperationState.ENDED


def test_subscribers_are_told_the_expired_intent_is_gone(svc):
    now = time.time()
    with svc.ctx.uow() as uow:
        uow.subscriptions.save(
            SubscriptionRecord(
                id=uuid.uuid4(),
                owner="peer",
                uss_base_url="http://peer.example",
                extents={},
                area=box(-77.1, 38.85, -77.0, 38.92),
                time_start=now - 3600,
                time_end=now + 3600,
                altitude_lower_m=0.0,
                altitude_upper_m=1000.0,
            )
        )
    op = accepted(svc, now - 60, now - 5)
    assert end_past_their_end(svc.ctx)["expired"] == 1
    with svc.engine.connect() as conn:
        rows = conn.execute(
            text(
                "SELECT peer_base_url, payload FROM uss_outbox WHERE operational_intent_id = :i ORDER BY id"
            ),
            {"i": op.id},
        ).all()
    assert [r.peer_base_url for r in rows] == ["http://peer.example"] * 2
    published, deleted = rows[0].payload, rows[1].payload
    assert published["operational_intent"]["reference"]["id"] == str(op.id)
    assert deleted["operational_intent_id"] == str(op.id) and "operational_intent" not in deleted
    assert (
        deleted["subscriptions"][0]["notification_index"]
        == published["subscriptions"][0]["notification_index"] + 1
    )


def insert_history(conn, op_id: uuid.UUID, t: float, owner: str = "alice") -> None:
    """A report and an operator event at ``t`` (POSIX s) for ``op_id``."""
    ts = {"t": time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime(t)), "op": op_id}
    conn.execute(
        text(
            "INSERT INTO telemetry (operation_id, time, position, altitude_m, conforming) "
            "VALUES (:op, CAST(:t AS timestamptz), ST_SetSRID(ST_MakePoint(-77.03, 38.88), 4326), 90, true)"
        ),
        ts,
    )
    conn.execute(
        text(
            "INSERT INTO operator_events (owner, operation_id, kind, time) "
            "VALUES (:owner, :op, 'state', CAST(:t AS timestamptz))"
        ),
        {**ts, "owner": owner},
    )


def test_retention_drops_old_partitions_and_keeps_what_is_live(svc):
    now = time.time()
    old = now - 10 * DAY  # past RETENTION_DAYS (7)
    gone = accepted(svc, now - 600, now - 300)
    assert end_past_their_end(svc.ctx)["expired"] == 1
    live = accepted(svc, now - 60, now + 3600)
    with svc.engine.begin() as conn:
        insert_history(conn, gone.id, old)
        insert_history(conn, live.id, old - DAY)  # a live flight's report from long ago (it matters)
        conn.execute(
            text(
                "INSERT INTO uss_outbox (peer_base_url, operational_intent_id, payload, created_at, "
                "delivered_at) VALUES ('http://p', :op, '{}', to_timestamp(:t), CASE WHEN :d THEN now() END)"
            ),
            [{"op": gone.id, "t": old, "d": False}, {"op": gone.id, "t": old - 2 * DAY, "d": True}],
        )
    first = maintain_partitions(svc.engine, svc.settings, now=now)
    day = lambda t: partition_name("x", float(int(t // DAY) * DAY), 86400).split("_")[1]  # noqa: E731
    assert f"telemetry_{day(old)}" in first.dropped and f"operator_events_{day(old)}" in first.dropped
    assert f"telemetry_{day(old - DAY)}" in first.kept  # the live operation's report
    assert f"uss_outbox_{day(old)}" in first.kept  # a notification still to deliver
    assert f"uss_outbox_{day(old - 2 * DAY)}" in first.dropped  # delivered long ago
    with svc.engine.connect() as conn:
        count = lambda sql: conn.execute(text(sql), {"g": gone.id, "l": live.id}).scalar_one()  # noqa: E731
        assert count("SELECT count(*) FROM telemetry WHERE operation_id = :g") == 0
        assert count("SELECT count(*) FROM telemetry WHERE operation_id = :l") == 1
        assert (
            count("SELECT count(*) FROM uss_outbox WHERE delivered_at IS NULL AND operational_intent_id = :g")
            == 1
        )
        assert count("SELECT count(*) FROM telemetry_default") == 0  # moved to their partitions first
        names = {p.name for p in partitions(conn, "volumes")}
        horizon = int((now + (svc.settings.limits.max_plan_horizon_days + 1) * DAY) // DAY) * DAY
        assert partition_name("volumes", horizon, 86400) in names  # made ahead: the plan horizon
        assert partition_name("volumes", int(now // DAY) * DAY, 86400) in names
        still = conn.execute(text("SELECT state FROM operations WHERE id = :l"), {"l": live.id}).scalar_one()
    assert still == "Accepted"
    with svc.ctx.uow() as uow:  # nothing live lost: its contract volume and its operation
        assert [v.time_end for v in uow.volumes.of(live.id)] == [pytest.approx(now + 3600, abs=1e-3)]
        assert uow.operations.get(gone.id) is not None  # the ended one's own record stays
    # the live flight ends: its old partition goes at the next maintenance
    with svc.ctx.locked() as uow:
        current = uow.operations.get(live.id, for_update=True)
        assert current is not None
        from app.services.operations.lifecycle import end_operation

        end_operation(uow, current, OperationState.CANCELLED, "test")
    second = maintain_partitions(svc.engine, svc.settings, now=now)
    assert f"telemetry_{day(old - DAY)}" in second.dropped and not second.created


def test_a_rebuild_loads_only_volumes_that_end_after_now(svc):
    now = time.time()
    op = accepted(svc, now - 120, now - 60)
    with svc.ctx.locked() as uow:  # a second, future volume: the operation is still live
        current = uow.operations.get(op.id, for_update=True)
        assert current is not None
        seq = uow.next_seq()
        uow.volumes.replace(
            op.id, [contract(op.id, 0, now - 120, now - 60), contract(op.id, 1, now + 60, now + 120)], seq
        )
        uow.operations.save(replace(current, seq=seq))
        stored = uow.volumes.of(op.id)
        state = uow.state.peek()
    assert len(stored) == 2
    view = AirspaceView(svc.settings.planning)
    with svc.ctx.uow() as uow:
        view.sync(uow, uow.state.peek())
    obstacles = view.index.obstacles(str(op.id))
    assert obstacles and all(o.time_start >= now + 59 for o in obstacles), [
        (o.time_start, o.time_end) for o in obstacles
    ]
    assert state.seq == view.seq
    with svc.engine.connect() as conn:  # the ended day partitions are not even read
        plan = conn.execute(
            text("EXPLAIN SELECT * FROM volumes WHERE operation_id = :i AND ends_at > now()"), {"i": op.id}
        ).scalars()
        read = " ".join(plan)
    yesterday = partition_name("volumes", int(now // DAY) * DAY - DAY, 86400)
    assert yesterday not in read and partition_name("volumes", int(now // DAY) * DAY + DAY, 86400) in read


@pytest.mark.bluesky
def test_a_worker_ends_an_accepted_operation_within_the_expiry_and_30_s(svc, processes):
    """The target, end to end: a real worker's janitor (OPERATIONS_EXPIRE_AFTER_S = 2)."""
    from app.api.app import create_app

    processes.worker(OPERATIONS_EXPIRE_AFTER_S="2")
    op = accepted(svc, -60.0, 5.0, relative=True)
    with svc.ctx.uow() as uow:
        end = max(v.time_end for v in uow.volumes.of(op.id))
    deadline = end + 2.0 + 30.0
    while state_of(svc, op.id).state is not OperationState.ENDED:
        assert time.time() < deadline, "not Ended within OPERATIONS_EXPIRE_AFTER_S + 30 s"
        time.sleep(0.5)
    assert state_of(svc, op.id).rejection_reason == "expired"
    with TestClient(create_app(container=svc)) as client:
        assert str(op.id) not in volumes_ids(client)
        assert client.get(f"/uss/v1/operational_intents/{op.id}").status_code == 404
