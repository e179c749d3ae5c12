"""Commit check, airspace-change propagation and operator modifications, on the real PostGIS with the
use cases in-process and a scripted Simulator (tests/scripted_sim.py) where a bad contract or a change
under a running job must be forced. No BlueSky here: the contracts come from the scripted fleets."""

from __future__ import annotations

import threading
import time
import uuid

import psycopg
import pytest
from shapely.geometry import box, mapping

from app.domain.contracts.check import zone_meets
from app.services.conversions import constraint_nfz, operational_volume
from app.services.operations.contract_job import generate_contract
from app.services.operations.janitor import reject_stuck
from app.services.records.airspace import Extent4D
from app.services.records.operations import Endpoint, Intent, OperationState, VolumeKind
from tests.scripted_sim import ScriptedSimulator
from tests.timeutil import at, iso

pytestmark = [pytest.mark.db]

T0 = at(hours=3)  # departures three hours ahead, on a whole minute


@pytest.fixture
def ctx(container):
    return container.ctx


def submit(ctx, o="0", d="2", t0=T0, window_s=300.0, **kw):
    from app.services.operations.submit import submit_operation

    intent = Intent(
        origin=Endpoint(vertiport=o),
        destination=Endpoint(vertiport=d),
        earliest_departure=t0,
        latest_departure=t0 + window_s,
        cruise_speed_mps=15.0,
        monte_carlo={"aircraft": 9, "seed": 1},
        **kw,
    )
    op = submit_operation(ctx, intent)
    assert op.state is OperationState.PLANNED, op.rejection_reason
    return op


def get(ctx, op_id):
    with ctx.uow() as uow:
        return uow.operations.get(op_id)


def volumes(ctx, op_id, kind=None):
    with ctx.uow() as uow:
        return uow.volumes.of(op_id, kind)


def same(vols) -> list[tuple]:
    """The volumes as stored facts (kind, ordinal, footprint, times, band), whatever their row ids."""
    return [
        (v.kind, v.ordinal, v.footprint.wkb, v.time_start, v.time_end, v.altitude_lower_m, v.altitude_upper_m)
        for v in vols
    ]


def events(url, op_id) -> list[str]:
    with psycopg.connect(url) as conn:
        rows = conn.execute("SELECT kind FROM operator_events WHERE operation_id = %s ORDER BY id", (op_id,))
        return [r[0] for r in rows]


def accepted(ctx, **kw):
    op = submit(ctx, **kw)
    assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.ACCEPTED
    return get(ctx, op.id)


def mid_box(ctx, op, half_m=150.0):
    """A WGS84 box of 2 half_m around the middle of the operation's route (local metres)."""
    frame = ctx.view.base_airspace.frame
    wp = op.route.waypoints_wgs84
    x, y = (
        frame.point_to_local(*wp[len(wp) // 2])
        if len(wp) > 2
        else frame.point_to_local((wp[0][0] + wp[-1][0]) / 2, (wp[0][1] + wp[-1][1]) / 2)
    )
    return frame.geometry_to_wgs84(box(x - half_m, y - half_m, x + half_m, y + half_m))


def add_constraint(ctx, polygon, t0, t1):
    from app.services.airspace.constraints import add_constraint_and_propagate as uc

    return uc(ctx, "test closure", Extent4D(polygon, t0, t1))[0]


# ------------------------------------------------------------------------------------ commit check
def test_an_honest_contract_is_accepted_with_its_route_version(ctx):
    op = accepted(ctx)
    assert op.state is OperationState.ACCEPTED
    assert op.route_version == 1 and op.contract_route_version == 1
    assert volumes(ctx, op.id, VolumeKind.RESERVATION) == []
    assert len(volumes(ctx, op.id, VolumeKind.CONTRACT)) > 5


@pytest.mark.parametrize(
    ("sim", "words"),
    [
        (ScriptedSimulator(offset_m=90.0), "outside its reservation corridor"),
        (ScriptedSimulator(altitude_m=150.0), "outside the intent's band"),
        (ScriptedSimulator(delay_s=40.0), "outside its reservation corridor"),
    ],
    ids=["corridor", "altitude", "late"],
)
def test_no_contract_outside_its_corridor_or_band_is_accepted(ctx, sim, words):
    op = submit(ctx)
    state = generate_contract(ctx, sim, op.id)
    final = get(ctx, op.id)
    assert state is OperationState.REJECTED and final.state is OperationState.REJECTED
    assert words in final.rejection_reason
    assert final.replans == ctx.settings.planning.max_replans
    assert sim.calls == ctx.settings.planning.max_replans + 1  # every re-planned route was simulated
    assert volumes(ctx, op.id) == []  # nothing was ever committed, the reservation is freed


def test_a_contract_of_a_replaced_route_version_is_not_accepted(ctx, fresh_db):
    """A change lands while the job simulates: the commit sees another route version and simulates the
    stored route again instead of accepting the old one."""
    op = submit(ctx)
    frame_box = mid_box(ctx, op)

    def change(call: int) -> None:
        if call == 1:  # while the first contract is "flying": a constraint over its route
            add_constraint(ctx, frame_box, T0 - 600, T0 + 7200)

    sim = ScriptedSimulator(before_return=change)
    assert generate_contract(ctx, sim, op.id) is OperationState.ACCEPTED
    final = get(ctx, op.id)
    assert sim.calls == 2
    assert final.route_version >= 3 and final.contract_route_version == final.route_version
    frame = ctx.view.base_airspace.frame
    with ctx.uow() as uow:
        (c,) = uow.constraints.active()
    zone = constraint_nfz(c, frame)
    assert not any(zone_meets(operational_volume(v, frame), zone) for v in volumes(ctx, op.id))
    assert "replan" in events(fresh_db, op.id)


# ------------------------------------------------------------------------- conflicts and priority
def test_a_contract_conflict_is_replanned_then_rejected_after_max_replans(ctx):
    other = accepted(ctx, o="2", d="0", t0=T0)
    op = submit(ctx, o="0", d="2", t0=T0)
    # the fleet flies 60 m north of its route, into nothing it reserved; every re-plan is flown the same way
    sim = ScriptedSimulator(offset_m=60.0)
    assert generate_contract(ctx, sim, op.id) is OperationState.REJECTED
    final = get(ctx, op.id)
    assert final.replans == ctx.settings.planning.max_replans
    assert "re-plan" in final.rejection_reason
    assert get(ctx, other.id).state is OperationState.ACCEPTED


def _foreign_body(ctx, op, priority: int) -> dict:
    from app.domain.volume4d import from_polygon_wgs84

    area = mid_box(ctx, op, half_m=80.0)
    vol = from_polygon_wgs84(area, 0.0, 500.0, op.departure - 60, op.arrival + 600).to_f3548()
    fid = str(uuid.uuid4())
    return {
        "operational_intent_id": fid,
        "operational_intent": {
            "reference": {
                "id": fid,
                "manager": "peer-uss",
                "uss_availability": "Normal",
                "version": 1,
                "state": "Accepted",
                "ovn": "peer-ovn-1",
                "time_start": vol["time_start"],
                "time_end": vol["time_end"],
                "uss_base_url": "http://peer.invalid",
                "subscription_id": "00000000-0000-4000-8000-000000000000",
            },
            "details": {"volumes": [vol], "off_nominal_volumes": [], "priority": priority},
        },
        "subscriptions": [],
    }


@pytest.mark.parametrize(("foreign_priority", "replanned"), [(0, True), (-1, False)])
def test_the_f3548_priority_rule_at_commit(ctx, foreign_priority, replanned):
    """A peer's intent over our route arrives while our contract is simulated: one of equal priority
    may not be conflicted with (re-plan around it); one of lower priority may (accepted as it is)."""
    from app.services.uss.foreign_intents import receive_notification

    op = submit(ctx, priority=0)
    body = _foreign_body(ctx, op, foreign_priority)
    sim = ScriptedSimulator(
        before_return=lambda call: call == 1 and receive_notification(ctx, "peer-uss", body)
    )
    assert generate_contract(ctx, sim, op.id) is OperationState.ACCEPTED
    final = get(ctx, op.id)
    assert (final.replans == 1) is replanned
    assert (final.route_version > 1) is replanned


# ----------------------------------------------------------------------------------- the janitor
def test_the_janitor_rejects_overdue_and_dead_job_operations(ctx, fresh_db):
    late = submit(ctx)
    dead = submit(ctx, o="4", d="5")
    with psycopg.connect(fresh_db, autocommit=True) as conn:
        conn.execute(
            "UPDATE operations SET deadline_at = now() - interval '1 second' WHERE id = %s", (late.id,)
        )
        conn.execute("UPDATE procrastinate_jobs SET status = 'failed' WHERE id = %s", (dead.job_id,))
    assert reject_stuck(ctx) == 2
    a, b = get(ctx, late.id), get(ctx, dead.id)
    assert a.state is OperationState.REJECTED and "no contract within" in a.rejection_reason
    assert b.state is OperationState.REJECTED and "contract job ended (failed)" in b.rejection_reason
    assert volumes(ctx, late.id) == [] and volumes(ctx, dead.id) == []
    assert reject_stuck(ctx) == 0


def test_the_janitor_decides_a_pending_replan_whose_job_died(ctx, fresh_db):
    """A constraint's re-plan job fails: the operation, whose contract meets the constraint, is
    Rejected with the reason and the constraint's id; an operator's change is dropped instead."""
    from app.services.airspace.constraints import add_constraint_and_propagate
    from app.services.operations.modify import IntentChange, modify_operation

    hit = accepted(ctx)
    changed = accepted(ctx, o="4", d="5")
    rec, _ = add_constraint_and_propagate(ctx, "closure", Extent4D(mid_box(ctx, hit), T0 - 600, T0 + 7200))
    moved = modify_operation(ctx, changed.id, changed.owner, changed.ovn, IntentChange(cruise_speed_mps=14.0))
    jobs = (get(ctx, hit.id).job_id, moved.job_id)
    with psycopg.connect(fresh_db, autocommit=True) as conn:
        conn.execute("UPDATE procrastinate_jobs SET status = 'failed' WHERE id = ANY(%s)", (list(jobs),))
    assert reject_stuck(ctx) == 2
    a, b = get(ctx, hit.id), get(ctx, changed.id)
    assert a.state is OperationState.REJECTED and str(rec.id) in a.rejection_reason
    assert "re-plan job ended (failed)" in a.rejection_reason
    assert b.state is OperationState.ACCEPTED and b.replan is None
    assert b.cruise_speed_mps == changed.cruise_speed_mps  # the old intent and contract again
    assert volumes(ctx, changed.id, VolumeKind.RESERVATION) == []
    assert "modification_rejected" in events(fresh_db, changed.id)


# --------------------------------------------------------------------------------- propagation
def test_a_constraint_replans_an_accepted_operation_keeping_the_old_contract_until_the_new_commits(
    ctx, fresh_db
):
    from app.services.airspace.constraints import add_constraint_and_propagate

    op = accepted(ctx)
    far = accepted(ctx, o="4", d="5")
    old_contract = volumes(ctx, op.id, VolumeKind.CONTRACT)
    rec, affected = add_constraint_and_propagate(
        ctx, "closure", Extent4D(mid_box(ctx, op), T0 - 600, T0 + 7200)
    )
    assert [(a.operation_id, a.state, a.action) for a in affected] == [(op.id, "Accepted", "replan_queued")]
    pending = get(ctx, op.id)
    assert pending.state is OperationState.ACCEPTED and pending.replan.cause == "constraint"
    assert pending.replan.constraint_id == rec.id and pending.route_stale
    assert pending.ovn == op.ovn  # unchanged until the new contract commits
    assert same(volumes(ctx, op.id, VolumeKind.CONTRACT)) == same(
        old_contract
    )  # still reserved and published
    assert pending.job_id is not None and pending.job_id != op.job_id
    with psycopg.connect(fresh_db) as conn:  # the re-plan job, queued in the constraint's transaction
        row = conn.execute(
            "SELECT status::text, args->>'operation_id', lock FROM procrastinate_jobs WHERE id = %s",
            (pending.job_id,),
        ).fetchone()
    assert row == ("todo", str(op.id), str(op.id))
    assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.ACCEPTED
    done = get(ctx, op.id)
    assert done.ovn != op.ovn and done.replan is None and not done.route_stale
    assert done.route_version > op.route_version and done.contract_route_version == done.route_version
    assert volumes(ctx, op.id, VolumeKind.RESERVATION) == []
    frame = ctx.view.base_airspace.frame
    zone = constraint_nfz(rec, frame)
    assert not any(zone_meets(operational_volume(v, frame), zone) for v in volumes(ctx, op.id))
    assert done.earliest_departure <= done.departure <= done.latest_departure
    assert get(ctx, far.id).ovn == far.ovn  # untouched
    kinds = events(fresh_db, op.id)
    assert kinds.index("replan") < kinds.index("replanned")


def test_a_constraint_over_the_destination_rejects_with_its_id(ctx):
    from app.services.airspace.constraints import add_constraint_and_propagate

    op = accepted(ctx)
    frame = ctx.view.base_airspace.frame
    dx, dy = frame.point_to_local(*op.destination_lonlat)
    closed = frame.geometry_to_wgs84(box(dx - 300, dy - 300, dx + 300, dy + 300))
    rec, affected = add_constraint_and_propagate(ctx, "pad closed", Extent4D(closed, T0 - 600, T0 + 86400))
    assert [a.operation_id for a in affected] == [op.id]
    assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.REJECTED
    final = get(ctx, op.id)
    assert str(rec.id) in final.rejection_reason and "no route" in final.rejection_reason
    assert volumes(ctx, op.id) == []


def test_a_constraint_marks_a_planned_operation_whose_job_then_replans_it(ctx):
    from app.services.airspace.constraints import add_constraint_and_propagate

    op = submit(ctx)
    rec, affected = add_constraint_and_propagate(
        ctx, "closure", Extent4D(mid_box(ctx, op), T0 - 600, T0 + 7200)
    )
    assert [(a.operation_id, a.action) for a in affected] == [(op.id, "replan")]
    assert get(ctx, op.id).route_stale
    assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.ACCEPTED
    frame = ctx.view.base_airspace.frame
    zone = constraint_nfz(rec, frame)
    assert not any(zone_meets(operational_volume(v, frame), zone) for v in volumes(ctx, op.id))


def test_an_activated_operation_is_flagged_not_moved(ctx, fresh_db):
    from app.services.airspace.constraints import add_constraint_and_propagate

    op = accepted(ctx)
    with psycopg.connect(fresh_db, autocommit=True) as conn:
        conn.execute("UPDATE operations SET state = 'Activated' WHERE id = %s", (op.id,))
    contract = volumes(ctx, op.id, VolumeKind.CONTRACT)
    rec, affected = add_constraint_and_propagate(
        ctx, "closure", Extent4D(mid_box(ctx, op), T0 - 600, T0 + 7200)
    )
    assert [(a.operation_id, a.state, a.action) for a in affected] == [(op.id, "Activated", "flagged")]
    final = get(ctx, op.id)
    assert final.flagged.constraint_id == rec.id and str(rec.id) in final.flagged.reason
    assert (
        same(volumes(ctx, op.id, VolumeKind.CONTRACT)) == same(contract)
        and final.route_version == op.route_version
    )
    assert "airspace_change" in events(fresh_db, op.id)


def test_an_airspace_import_with_a_new_nfz_replans_what_it_meets(ctx, dc_doc):
    from app.services.airspace.importing import import_and_propagate

    op = accepted(ctx)
    doc = dict(dc_doc)
    nfz = {
        "type": "Feature",
        "properties": {"kind": "nfz", "id": "nfz-new", "name": "new school"},
        "geometry": mapping(mid_box(ctx, op, half_m=60.0)),
    }
    doc["features"] = [*dc_doc["features"], nfz]
    _, _, affected = import_and_propagate(ctx, doc)
    assert [(a.operation_id, a.action) for a in affected] == [(op.id, "replan_queued")]
    assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.ACCEPTED
    assert get(ctx, op.id).route_version > op.route_version


# ------------------------------------------------------------------------------- modifications
def test_modify_an_accepted_operation_then_commit_the_new_contract(ctx, fresh_db):
    from app.services.operations.modify import IntentChange, modify_operation

    op = accepted(ctx)
    old_contract = volumes(ctx, op.id, VolumeKind.CONTRACT)
    changed = modify_operation(
        ctx, op.id, op.owner, op.ovn, IntentChange(earliest_departure=T0 + 600, latest_departure=T0 + 900)
    )
    assert changed.state is OperationState.ACCEPTED and changed.replan.cause == "modification"
    assert changed.ovn != op.ovn and changed.earliest_departure == T0 + 600
    assert same(volumes(ctx, op.id, VolumeKind.CONTRACT)) == same(
        old_contract
    )  # the old contract stays in force
    assert T0 + 600 <= changed.departure <= T0 + 900
    assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.ACCEPTED
    done = get(ctx, op.id)
    assert done.replan is None and done.contract_route_version == done.route_version
    assert min(v.time_start for v in volumes(ctx, op.id)) >= T0 + 600 - 5
    assert "modified" in events(fresh_db, op.id)


def test_a_stale_ovn_or_an_unplannable_change_leaves_the_old_contract(ctx):
    from app.services.errors import Conflict, InvalidInput
    from app.services.operations.modify import IntentChange, modify_operation

    op = accepted(ctx)
    contract = volumes(ctx, op.id, VolumeKind.CONTRACT)
    with pytest.raises(Conflict, match="stale"):
        modify_operation(ctx, op.id, op.owner, "not-the-ovn", IntentChange(cruise_speed_mps=14.0))
    with pytest.raises(InvalidInput):
        modify_operation(ctx, op.id, op.owner, op.ovn, IntentChange(altitude_lower_m=130.0))
    # the destination is closed for the whole new window: no route, 409 that says why
    from app.services.airspace.constraints import add_constraint_and_propagate

    frame = ctx.view.base_airspace.frame
    dx, dy = frame.point_to_local(*op.destination_lonlat)
    closed = frame.geometry_to_wgs84(box(dx - 300, dy - 300, dx + 300, dy + 300))
    add_constraint_and_propagate(ctx, "later closure", Extent4D(closed, T0 + 3000, T0 + 86400))
    with pytest.raises(Conflict, match="cannot be planned"):
        modify_operation(
            ctx,
            op.id,
            op.owner,
            op.ovn,
            IntentChange(earliest_departure=T0 + 3600, latest_departure=T0 + 3900),
        )
    kept = get(ctx, op.id)
    assert kept.ovn == op.ovn and kept.replan is None
    assert same(volumes(ctx, op.id, VolumeKind.CONTRACT)) == same(contract)
    with ctx.locked():  # the cached index still holds the operation's contract: others plan around it
        assert len(ctx.view.index.obstacles(str(op.id))) == len(contract)


def test_concurrent_modifications_of_one_operation_serialise(container):
    from app.bootstrap import build
    from app.services.errors import Conflict
    from app.services.operations.modify import IntentChange, modify_operation

    ctx = container.ctx
    op = accepted(ctx)
    other = build(container.settings)  # a second process view of the same database
    results: list[str] = []
    barrier = threading.Barrier(2)

    def change(c, speed):
        barrier.wait()
        try:
            modify_operation(c, op.id, op.owner, op.ovn, IntentChange(cruise_speed_mps=speed))
            results.append("ok")
        except Conflict as exc:
            results.append(str(exc))

    threads = [
        threading.Thread(target=change, args=(ctx, 14.0)),
        threading.Thread(target=change, args=(other.ctx, 16.0)),
    ]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=120)
    other.close()
    assert sorted(r == "ok" for r in results) == [False, True], results
    assert any("stale" in r for r in results)
    final = get(ctx, op.id)
    assert final.version == op.version + 1 and final.replan.cause == "modification"


def test_put_operations_over_http(container):
    from fastapi.testclient import TestClient

    from app.api.app import create_app

    ctx = container.ctx
    op = accepted(ctx)
    with TestClient(create_app(container=container)) as client:
        r = client.put(f"/operations/{op.id}", json={"ovn": op.ovn, "cruise_speed_mps": 14.0})
        assert r.status_code == 202, r.text
        body = r.json()
        assert body["ovn"] != op.ovn and body["replan"]["cause"] == "modification"
        r = client.put(f"/operations/{op.id}", json={"ovn": op.ovn, "cruise_speed_mps": 13.0})
        assert r.status_code == 409 and r.headers["content-type"].startswith("application/problem+json")
        r = client.put(f"/operations/{op.id}", json={"ovn": body["ovn"]})
        assert r.status_code == 422
        c = client.post(
            "/constraints",
            json={
                "name": "closure",
                "geometry": mapping(mid_box(ctx, op)),
                "time_start": iso(T0 - 600),
                "time_end": iso(T0 + 7200),
            },
        )
        assert c.status_code == 201, c.text
        assert [a["operation_id"] for a in c.json()["properties"]["affected_operations"]] == [str(op.id)]


def test_wait_true_times_out_with_202(container):
    from fastapi.testclient import TestClient

    from app.api.app import create_app

    with TestClient(create_app(container=container)) as client:  # no worker runs: nothing decides
        body = {
            "origin": "0",
            "destination": "2",
            "earliest_departure": iso(T0),
            "latest_departure": iso(T0 + 300),
            "cruise_speed_mps": 15,
        }
        r = client.post("/operations", params={"wait": "true", "timeout": 1}, json=body)
    assert r.status_code == 202, r.text
    assert r.json()["state"] == "Planned"


def test_put_wait_true_answers_once_the_change_is_decided(container):
    """PUT ?wait=true: 202 with the re-plan pending while nothing decides it; 200 once the contract job
    commits the new contract (run here in the test's own thread, as a worker would)."""
    from fastapi.testclient import TestClient

    from app.api.app import create_app

    ctx = container.ctx
    op = accepted(ctx)
    with TestClient(create_app(container=container)) as client:
        r = client.put(
            f"/operations/{op.id}", params={"wait": "true", "timeout": 1}, json={"ovn": op.ovn, "priority": 3}
        )
        assert r.status_code == 202, r.text
        pending = r.json()
        assert pending["state"] == "Accepted" and pending["replan"]["cause"] == "modification"

        answer: dict = {}
        waiting = threading.Thread(
            target=lambda: answer.update(
                r=client.put(
                    f"/operations/{op.id}",
                    params={"wait": "true", "timeout": 60},
                    json={"ovn": pending["ovn"], "cruise_speed_mps": 14.0},
                )
            )
        )
        waiting.start()
        deadline = time.time() + 30
        while get(ctx, op.id).ovn == pending["ovn"] and time.time() < deadline:  # the second change stored
            time.sleep(0.05)
        assert waiting.is_alive()  # still waiting: nothing has decided the change yet
        assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.ACCEPTED
        waiting.join(timeout=60)
        assert not waiting.is_alive()
    r = answer["r"]
    assert r.status_code == 200, r.text
    done = r.json()
    assert done["state"] == "Accepted" and done["replan"] is None and done["cruise_speed_mps"] == 14.0
    assert done["ovn"] == get(ctx, op.id).ovn


# ------------------------------------------------------------- re-plans searched without the lock
def _point_far_from(ctx, route, vols):
    """A point of ``route`` (local metres) as far as can be from the volumes ``vols``, and that distance."""
    import numpy as np
    import shapely

    frame = ctx.view.base_airspace.frame
    held = shapely.union_all([frame.geometry_to_local(v.footprint) for v in vols])
    line = shapely.LineString(route.waypoints)
    points = [line.interpolate(f, normalized=True) for f in np.linspace(0.2, 0.8, 61)]
    best = max(points, key=held.distance)
    return (best.x, best.y), held.distance(best)


def _search_with(monkeypatch, during):
    """Wrap the contract job's route search: ``during(k, route)`` runs after search k returned a route,
    before the job looks at it (the moment a concurrent request can change the world under it)."""
    from app.services.operations import contract_commit
    real = contract_commit.plan
    routes = []

    def searched(c, req):
        route = real(c, req)
        routes.append(route)
        during(len(routes), route)
        return route

    monkeypatch.setattr(contract_commit, "plan", searched)
    return routes


def _concurrently(fn) -> None:
    """Run ``fn`` in another thread and wait for it: it must finish while the caller is mid-search, so
    a request that needed the airspace lock proves the search does not hold it (it would wait here
    until the time-out)."""
    errors: list[BaseException] = []

    def run() -> None:
        try:
            fn()
        except BaseException as exc:  # reported to the test below
            errors.append(exc)

    th = threading.Thread(target=run)
    th.start()
    th.join(timeout=30)
    assert not th.is_alive(), "the concurrent request waited for the searching job"
    assert not errors, errors


@pytest.mark.parametrize("meets", [True, False], ids=["meets-the-new-route", "elsewhere"])
def test_a_constraint_posted_during_an_unlocked_replan_search(container, monkeypatch, meets):
    """A constraint committed (by another process, in another thread) while the job's re-plan search
    runs without the lock: the route found is stored only if it is still clear of it. A constraint on
    that route makes the job search again (never storing or committing into it); one elsewhere lets the
    first route stand."""
    from app.bootstrap import build
    from app.services.airspace.constraints import add_constraint_and_propagate
    from app.services.operations import contract_job as gc

    ctx = container.ctx
    op = accepted(ctx)
    first, _ = add_constraint_and_propagate(ctx, "closure", Extent4D(mid_box(ctx, op), T0 - 600, T0 + 7200))
    old_contract = volumes(ctx, op.id, VolumeKind.CONTRACT)
    other = build(container.settings)  # a second process (an API replica) on the same database
    frame = ctx.view.base_airspace.frame
    posted = []
    checks: list[bool] = []

    def post_second(k, route):
        if k != 1:
            return
        if meets:  # a small box on the new route, away from the old contract (so the old is not met)
            (x, y), room = _point_far_from(ctx, route, old_contract)
            assert room > 80.0
            area = frame.geometry_to_wgs84(box(x - 30, y - 30, x + 30, y + 30))
        else:  # over a vertiport this operation never uses
            px, py = ctx.view.base_airspace.vertiport("7").xy
            area = frame.geometry_to_wgs84(box(px - 30, py - 30, px + 30, py + 30))

        def post():
            rec, affected = add_constraint_and_propagate(
                other.ctx, "second", Extent4D(area, T0 - 600, T0 + 7200)
            )
            assert affected == []  # it meets no stored volume: only the unstored route, if anything
            posted.append(rec)

        _concurrently(post)

    routes = _search_with(monkeypatch, post_second)
    real_check = gc.still_clear
    monkeypatch.setattr(gc, "still_clear", lambda *a: checks.append(real_check(*a)) or checks[-1])
    try:
        assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.ACCEPTED
    finally:
        other.close()
    final = get(ctx, op.id)
    assert checks == ([False, True] if meets else [True])
    assert len(routes) == (2 if meets else 1)  # searched again only when the route was met
    assert final.contract_route_version == final.route_version > op.route_version
    stored = volumes(ctx, op.id)
    for rec in (first, *posted):
        zone = constraint_nfz(rec, frame)
        assert not any(zone_meets(operational_volume(v, frame), zone) for v in stored)
    with ctx.locked():  # the cached index holds exactly the operation's stored contract again
        assert len(ctx.view.index.obstacles(str(op.id))) == len(stored)


def test_an_operation_changed_during_the_unlocked_search_stores_nothing_from_it(container, monkeypatch):
    """The operator changes the operation (another process) while its re-plan searches: the route
    found is dropped (the operation has another route version), the process's index gets the
    operation's volumes back, and the job decides the changed operation."""
    from app.bootstrap import build
    from app.services.airspace.constraints import add_constraint_and_propagate
    from app.services.operations.modify import IntentChange, modify_operation

    ctx = container.ctx
    op = accepted(ctx)
    add_constraint_and_propagate(ctx, "closure", Extent4D(mid_box(ctx, op), T0 - 600, T0 + 7200))
    marked = get(ctx, op.id)
    other = build(container.settings)

    def change(k, route):
        if k == 1:
            _concurrently(
                lambda: modify_operation(
                    other.ctx, op.id, op.owner, marked.ovn, IntentChange(cruise_speed_mps=14.0)
                )
            )

    routes = _search_with(monkeypatch, change)
    try:
        assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.ACCEPTED
    finally:
        other.close()
    final = get(ctx, op.id)
    assert len(routes) == 1  # the modification stored its own route: the job simulated that one
    assert final.cruise_speed_mps == 14.0 and final.contract_route_version == final.route_version
    with ctx.locked():
        assert len(ctx.view.index.obstacles(str(op.id))) == len(volumes(ctx, op.id))


def test_no_route_found_without_the_lock_rejects_even_after_other_commits(container, monkeypatch):
    """The search finds no route while another process commits a constraint elsewhere: the job rejects
    with the reason and the first constraint's id, without searching again under the lock."""
    from app.bootstrap import build
    from app.services.airspace.constraints import add_constraint_and_propagate
    from app.services.operations import contract_commit

    ctx = container.ctx
    op = accepted(ctx)
    frame = ctx.view.base_airspace.frame
    dx, dy = frame.point_to_local(*op.destination_lonlat)
    closed = frame.geometry_to_wgs84(box(dx - 300, dy - 300, dx + 300, dy + 300))
    rec, _ = add_constraint_and_propagate(ctx, "pad closed", Extent4D(closed, T0 - 600, T0 + 86400))
    other = build(container.settings)
    px, py = ctx.view.base_airspace.vertiport("7").xy
    elsewhere = frame.geometry_to_wgs84(box(px - 30, py - 30, px + 30, py + 30))
    real = contract_commit.plan
    searches = []

    def searched(c, req):
        searches.append(req)
        try:
            return real(c, req)
        finally:
            _concurrently(
                lambda: add_constraint_and_propagate(
                    other.ctx, "elsewhere", Extent4D(elsewhere, T0, T0 + 600)
                )
            )

    monkeypatch.setattr(contract_commit, "plan", searched)
    try:
        assert generate_contract(ctx, ScriptedSimulator(), op.id) is OperationState.REJECTED
    finally:
        other.close()
    final = get(ctx, op.id)
    assert len(searches) == 1
    assert str(rec.id) in final.rejection_reason and "no route" in final.rejection_reason
    assert volumes(ctx, op.id) == []
