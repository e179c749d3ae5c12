"""Vertiport pads on the real PostGIS, use cases in-process: the scheduler keeps take-offs and landings
apart on a vertiport's pads, the database's exclusion constraint refuses a double booking, slots are
freed on cancel and expiry, become the contract's on commit, and an import that lowers the pads
re-plans or rejects what no longer fits."""

from __future__ import annotations

import copy

import psycopg
import pytest

from app.services.airspace.importing import import_airspace, import_and_propagate
from app.services.operations.cancel import cancel_operation
from app.services.operations.contract_job import generate_contract
from app.services.operations.janitor import reject_stuck
from app.services.operations.submit import submit_operation
from app.services.records.operations import Endpoint, Intent, OperationState
from app.services.records.pads import SlotKind
from tests.scripted_sim import ScriptedSimulator
from tests.timeutil import at

pytestmark = [pytest.mark.db]

T0 = at(hours=5)
WINDOW_S = 600.0
MOVEMENT_S = 60.0


def with_pads(doc: dict, pads: dict[str, int], movement_s: float | None = MOVEMENT_S) -> dict:
    """The scenario with ``pads`` on these vertiports (and ``movement_s`` on every vertiport)."""
    out = copy.deepcopy(doc)
    for f in out["features"]:
        p = f["properties"]
        if p["kind"] == "vertiport":
            p["pads"] = pads.get(str(p["id"]), 4)
            if movement_s is not None:
                p["movement_s"] = movement_s
    return out


@pytest.fixture
def ctx(container, dc_doc):
    import_airspace(container.ctx, with_pads(dc_doc, {"0": 1}))
    return container.ctx


def intent(
    o: str = "0", d: str = "2", t0: float = T0, window_s: float = WINDOW_S, owner: str = "alice"
) -> Intent:
    return Intent(
        origin=Endpoint(vertiport=o),
        destination=Endpoint(vertiport=d),
        earliest_departure=t0,
        latest_departure=t0 + window_s,
        cruise_speed_mps=15.0,
        monte_carlo={"aircraft": 9, "seed": 1},
        owner=owner,
    )


def slots(ctx, op_id, kind=None):
    with ctx.uow() as uow:
        return uow.pads.of(op_id, kind)


def all_slots(url: str) -> list[tuple]:
    with psycopg.connect(url) as conn:
        return conn.execute(
            "SELECT operation_id, vertiport_id, pad, movement, kind, lower(during), upper(during) "
            "FROM pad_slots ORDER BY lower(during)"
        ).fetchall()


def test_thirty_intents_from_one_single_pad_vertiport(ctx, fresh_db):
    dests = ["1", "2", "3", "4", "5", "6", "7", "8", "9"]
    ops = [submit_operation(ctx, intent(d=dests[k % len(dests)])) for k in range(30)]
    planned = [o for o in ops if o.state is OperationState.PLANNED]
    rejected = [o for o in ops if o.state is OperationState.REJECTED]
    assert len(planned) + len(rejected) == 30
    assert len(planned) >= 9
    assert rejected, "30 take-offs of 60 s cannot all fit a 10-minute window on one pad"
    for o in rejected:
        assert "no free pad at vertiport '0'" in (o.rejection_reason or ""), o.rejection_reason
    deps = sorted(float(o.departure) for o in planned if o.departure is not None)
    assert all(b - a >= MOVEMENT_S - 1e-6 for a, b in zip(deps, deps[1:], strict=False)), deps
    # the stored slots: one take-off slot at "0" per planned operation, all on its single pad
    rows = [r for r in all_slots(fresh_db) if r[1] == "0"]
    assert len(rows) == len(planned) and {r[2] for r in rows} == {1}
    assert all(r[3] == "departure" and r[4] == "reservation" for r in rows)
    ends = [(r[5].timestamp(), r[6].timestamp()) for r in rows]
    assert all(a[1] <= b[0] for a, b in zip(ends, ends[1:], strict=False))
    # every planned one also holds a landing slot at its destination
    for o in planned:
        kinds = sorted(s.movement for s in slots(ctx, o.id))
        assert kinds == ["arrival", "departure"]


def test_the_exclusion_constraint_refuses_an_overlapping_slot(ctx, fresh_db):
    op = submit_operation(ctx, intent())
    assert op.state is OperationState.PLANNED
    other = submit_operation(ctx, intent())
    assert other.state is OperationState.PLANNED
    with psycopg.connect(fresh_db) as conn:
        row = conn.execute(
            "SELECT vertiport_id, pad, during FROM pad_slots "
            "WHERE operation_id = %s AND movement = 'departure'",
            (op.id,),
        ).fetchone()
        assert row is not None
        with pytest.raises(psycopg.errors.ExclusionViolation):
            conn.execute(
                "INSERT INTO pad_slots (operation_id, vertiport_id, pad, movement, kind, during, seq) "
                "VALUES (%s, %s, %s, 'departure', 'reservation', "
                "tstzrange(lower(%s::tstzrange) + interval '10 seconds', upper(%s::tstzrange) + interval "
                "'10 seconds', '[)'), 0)",
                (other.id, row[0], row[1], row[2], row[2]),
            )
    with psycopg.connect(fresh_db) as conn:  # the same range on another pad, or touching, is fine
        conn.execute(
            "INSERT INTO pad_slots (operation_id, vertiport_id, pad, movement, kind, during, seq) "
            "VALUES (%s, %s, %s, 'departure', 'reservation', tstzrange(upper(%s::tstzrange), "
            "upper(%s::tstzrange) + interval '1 second', '[)'), 0)",
            (other.id, row[0], row[1], row[2], row[2]),
        )


def test_cancel_and_expiry_free_the_slots_and_the_contract_takes_them(ctx, fresh_db):
    a = submit_operation(ctx, intent())
    b = submit_operation(ctx, intent())
    assert {s.movement for s in slots(ctx, a.id)} == {"departure", "arrival"}
    cancel_operation(ctx, a.id, "alice")
    assert slots(ctx, a.id) == []
    c = submit_operation(ctx, intent())  # takes the freed first take-off slot
    assert c.departure == a.departure
    with psycopg.connect(fresh_db) as conn:  # b's contract is overdue: the janitor rejects it
        conn.execute("UPDATE operations SET deadline_at = now() - interval '1 second' WHERE id = %s", (b.id,))
    reject_stuck(ctx)
    assert slots(ctx, b.id) == []
    assert generate_contract(ctx, ScriptedSimulator(), c.id) is OperationState.ACCEPTED
    assert {s.movement for s in slots(ctx, c.id, SlotKind.CONTRACT)} == {"departure", "arrival"}
    assert slots(ctx, c.id, SlotKind.RESERVATION) == []


def test_an_import_that_lowers_the_pads_replans_what_no_longer_fits(ctx, dc_doc, fresh_db):
    import_airspace(ctx, with_pads(dc_doc, {"0": 3}, movement_s=90.0))
    ops = [
        submit_operation(ctx, intent(d=d, window_s=60.0)) for d in ("2", "3", "4")
    ]  # 30 s apart, 90 s each
    assert [o.state for o in ops] == [OperationState.PLANNED] * 3, [o.rejection_reason for o in ops]
    assert [o.departure - T0 for o in ops] == [0.0, 30.0, 60.0]
    assert [s.pad for o in ops for s in slots(ctx, o.id) if s.movement == "departure"] == [1, 2, 3]
    _, _, affected = import_and_propagate(ctx, with_pads(dc_doc, {"0": 1}, movement_s=90.0))
    why = {a.operation_id: a.reason for a in affected}
    # (an import re-plans the operations whose corridors touch its NFZs too; those reasons name the NFZs)
    assert ops[1].id in why and ops[2].id in why, why
    assert any("vertiport '0' now has 1 pad(s): its take-off slot no longer fits" in r for r in why.values())
    for o in ops:
        decided = generate_contract(ctx, ScriptedSimulator(), o.id)
        with ctx.uow() as uow:
            cur = uow.operations.get(o.id)
        if o is ops[0]:  # the first take-off keeps the one pad (re-planned or not, it still fits)
            assert decided is OperationState.ACCEPTED, cur.rejection_reason
            assert [s.pad for s in slots(ctx, o.id) if s.movement == "departure"] == [1]
        else:  # the first holds the one pad over the whole window: rejected, with the reason
            assert decided is OperationState.REJECTED
            assert "vertiport '0'" in (cur.rejection_reason or ""), cur.rejection_reason
            assert slots(ctx, o.id) == []


def test_a_lowered_pad_count_moves_a_slot_to_a_free_pad(ctx, dc_doc):
    import_airspace(ctx, with_pads(dc_doc, {"0": 2}, movement_s=90.0))
    a = submit_operation(ctx, intent(window_s=0.0))
    b = submit_operation(ctx, intent(t0=T0 + 30.0, window_s=0.0))
    assert [s.pad for s in slots(ctx, b.id) if s.movement == "departure"] == [2]
    cancel_operation(ctx, a.id, "alice")
    import_airspace(ctx, with_pads(dc_doc, {"0": 1}, movement_s=90.0))
    with ctx.uow() as uow:  # (the import may re-plan it for its NFZs, never for its pad)
        replan = uow.operations.get(b.id).replan
        assert replan is None or "vertiport" not in (replan.reason or ""), replan
    assert [s.pad for s in slots(ctx, b.id) if s.movement == "departure"] == [1]


def test_lon_lat_endpoints_hold_no_pad(ctx):
    ctx.presync()
    v = ctx.view.base_airspace.vertiport("2")
    op = submit_operation(
        ctx,
        Intent(
            origin=Endpoint(lon=v.lon + 0.003, lat=v.lat),
            destination=Endpoint(vertiport="3"),
            earliest_departure=T0,
            latest_departure=T0 + 60,
            cruise_speed_mps=15.0,
            owner="bob",
        ),
    )
    assert op.state is OperationState.PLANNED, op.rejection_reason
    assert [(s.vertiport_id, s.movement) for s in slots(ctx, op.id)] == [("3", "arrival")]


def test_the_commit_re_checks_the_slots(ctx, fresh_db):
    from app.services.operations import pad_slots

    op = submit_operation(ctx, intent())
    with psycopg.connect(fresh_db) as conn:  # a bug (simulated) lost its take-off slot
        conn.execute("DELETE FROM pad_slots WHERE operation_id = %s AND movement = 'departure'", (op.id,))
    with ctx.locked() as uow:
        cur = uow.operations.get(op.id)
        problems = pad_slots.commit_problems(uow, ctx, cur)
    assert problems == ["its departure at vertiport '0' holds no pad slot"]
    sim = ScriptedSimulator()
    assert generate_contract(ctx, sim, op.id) is OperationState.ACCEPTED  # refused once, re-planned
    assert sim.calls == 2
    with ctx.uow() as uow:
        assert uow.operations.get(op.id).replans == 1
    assert {s.movement for s in slots(ctx, op.id, SlotKind.CONTRACT)} == {"departure", "arrival"}


def test_spread_pads_take_simultaneous_departures_each_from_its_own_pad(ctx, dc_doc):
    doc = with_pads(dc_doc, {"0": 4, "2": 4})
    for f in doc["features"]:
        if f["properties"]["kind"] == "vertiport" and str(f["properties"]["id"]) in ("0", "2"):
            f["properties"]["pad_spacing_m"] = 150.0
    import_airspace(ctx, doc)
    ops = [submit_operation(ctx, intent(window_s=0.0)) for _ in range(2)]  # one slot: T0 only
    assert [o.state for o in ops] == [OperationState.PLANNED] * 2, [o.rejection_reason for o in ops]
    ctx.presync()
    air = ctx.view.base_airspace
    places = {"0": air.vertiport("0").pad_positions, "2": air.vertiport("2").pad_positions}
    take_off_pads = []
    for o in ops:
        first, last = o.route.waypoints_wgs84[0], o.route.waypoints_wgs84[-1]
        ends = (air.frame.point_to_local(*first), air.frame.point_to_local(*last))
        for s in slots(ctx, o.id):  # each slot is on the pad at the route's own end point
            place = places[s.vertiport_id][s.pad - 1]
            end = ends[0] if s.movement == "departure" else ends[1]
            assert abs(place[0] - end[0]) < 0.5 and abs(place[1] - end[1]) < 0.5, (s, end)
        take_off_pads += [s.pad for s in slots(ctx, o.id) if s.movement == "departure"]
    assert len(set(take_off_pads)) == 2  # two pads at once: from one point the second could not go
    for o in ops:  # and each contract commits on its pads
        decided = generate_contract(ctx, ScriptedSimulator(), o.id)
        with ctx.uow() as uow:
            assert decided is OperationState.ACCEPTED, uow.operations.get(o.id).rejection_reason
        assert {s.movement for s in slots(ctx, o.id, SlotKind.CONTRACT)} == {"departure", "arrival"}
    import_airspace(ctx, with_pads(dc_doc, {"0": 4, "2": 4}))  # the same pads, all at the point
    single = [submit_operation(ctx, intent(t0=T0 + 3600.0, window_s=0.0)) for _ in range(2)]
    assert [o.state for o in single] == [OperationState.PLANNED, OperationState.REJECTED]
