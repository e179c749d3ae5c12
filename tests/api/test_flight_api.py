"""The operation in flight over HTTP (TestClient, real PostGIS, real dev-key tokens): activation, end,
telemetry, the conformance monitor, off-nominal volumes, operator events, the F3548 telemetry endpoint.

Contracts are real service contracts fitted from a scripted fleet (tests/scripted_sim.py: the fleet
flies the route on schedule), so positions on the route at cruise time conform and a position 100 m
beside it does not. Reports run up to a few minutes ahead of now (the departure is ahead), which the
test settings allow (CONFORMANCE_MAX_FUTURE_S = 1 h).
"""

from __future__ import annotations

import json
import math
import time
import uuid

import numpy as np
import pytest
from fastapi.testclient import TestClient
from implicitdict import ImplicitDict
from uas_standards.astm.f3548.v21 import api as f3548

from app.api.auth import SCOPE_STRATEGIC_COORDINATION, AuthSettings, mint_dev_token
from tests.scripted_sim import ScriptedSimulator
from tests.timeutil import iso

pytestmark = pytest.mark.db


@pytest.fixture
def env(fresh_db, tmp_path):
    from app.api.app import create_app
    from app.bootstrap import build
    from app.settings import ConformanceSettings, DatabaseSettings, Settings

    auth = AuthSettings(mode="dev", dev_key_dir=tmp_path / "keys")
    conf = ConformanceSettings(max_future_s=3600.0, contingent_after_s=20.0, max_gap_s=10.0)
    c = build(Settings(database=DatabaseSettings(url=fresh_db), auth=auth, conformance=conf))
    with TestClient(create_app(container=c)) as client:
        yield client, auth, c
    c.close()


def hdr(auth: AuthSettings, subject: str, *scopes: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {mint_dev_token(auth, subject, scopes or None)}"}


def problem(r, status: int) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    return r.json()


def accepted(client, auth, container, departs_in_s: float = 120.0, owner: str = "alice") -> dict:
    """An Accepted operation of ``owner`` (contract fitted from the scripted fleet)."""
    from app.services.operations.contract_job import generate_contract

    t = math.floor(time.time() + departs_in_s)
    body = {
        "origin": "0",
        "destination": "2",
        "earliest_departure": iso(t),
        "latest_departure": iso(t + 60),
        "cruise_speed_mps": 15,
    }
    r = client.post("/operations", json=body, headers=hdr(auth, owner))
    assert r.status_code == 202, r.text
    op_id = uuid.UUID(r.json()["id"])
    generate_contract(container.ctx, ScriptedSimulator(), op_id)
    op = client.get(f"/operations/{op_id}", headers=hdr(auth, owner)).json()
    assert op["state"] == "Accepted", op
    return op


def parse(value: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(value.replace("Z", "+00:00")).timestamp()


def nominal(op: dict, t: float, north_m: float = 0.0) -> dict:
    """The report of an aircraft on schedule at t (optionally ``north_m`` metres north of it)."""
    etas = np.array([parse(e["eta"]) for e in op["etas"]])
    lon = float(np.interp(t, etas, [e["lon"] for e in op["etas"]]))
    lat = float(np.interp(t, etas, [e["lat"] for e in op["etas"]])) + north_m / 111_320.0
    alt = (op["altitude_lower_m"] + op["altitude_upper_m"]) / 2.0
    return {"time": iso(t), "lon": lon, "lat": lat, "altitude_m": alt, "ground_speed_mps": 15.0}


def lock_counts(client, use_case: str) -> tuple[float, float]:
    """The airspace lock's wait and hold sample counts of ``use_case`` in ``GET /metrics``."""
    from prometheus_client.parser import text_string_to_metric_families

    counts = {
        (s.name, s.labels.get("use_case")): s.value
        for f in text_string_to_metric_families(client.get("/metrics").text)
        for s in f.samples
    }
    return tuple(  # type: ignore[return-value]
        counts.get((f"uam_airspace_lock_{k}_seconds_count", use_case), 0.0) for k in ("wait", "hold")
    )


def activate(client, auth, op: dict, owner: str = "alice") -> dict:
    r = client.post(f"/operations/{op['id']}/activate", params={"ovn": op["ovn"]}, headers=hdr(auth, owner))
    assert r.status_code == 200, r.text
    return r.json()


def post(client, auth, op: dict, reports: list[dict], owner: str = "alice"):
    return client.post(
        f"/operations/{op['id']}/telemetry", json={"reports": reports}, headers=hdr(auth, owner)
    )


def test_activation_is_owner_only_ovn_checked_and_inside_the_window(env):
    client, auth, c = env
    op = accepted(client, auth, c)
    url = f"/operations/{op['id']}/activate"
    problem(client.post(url, params={"ovn": op["ovn"]}, headers=hdr(auth, "bob")), 403)
    problem(client.post(url, params={"ovn": "stale"}, headers=hdr(auth, "alice")), 409)
    live = activate(client, auth, op)
    assert live["state"] == "Activated" and live["ovn"] != op["ovn"]
    problem(client.post(url, params={"ovn": live["ovn"]}, headers=hdr(auth, "alice")), 409)  # not Accepted
    later = accepted(client, auth, c, departs_in_s=3 * 3600.0)
    body = problem(
        client.post(
            f"/operations/{later['id']}/activate", params={"ovn": later["ovn"]}, headers=hdr(auth, "alice")
        ),
        409,
    )
    assert "activation window" in body["detail"]


def test_nominal_telemetry_stays_activated_and_a_retried_batch_is_stored_once(env):
    client, auth, c = env
    op = activate(client, auth, accepted(client, auth, c))
    dep = parse(op["departure"])
    batch = [nominal(op, dep + k) for k in range(30)]
    r = post(client, auth, op, batch)
    assert r.status_code == 200, r.text
    assert r.json()["state"] == "Activated" and r.json()["stored"] == 30 and r.json()["violations"] == []
    again = post(client, auth, op, batch).json()
    assert again["stored"] == 0 and again["state"] == "Activated"
    got = client.get(f"/operations/{op['id']}/telemetry", headers=hdr(auth, "alice")).json()
    assert len(got["reports"]) == 30 and all(x["conforming"] for x in got["reports"])
    after = client.get(
        f"/operations/{op['id']}/telemetry", params={"after": iso(dep + 9)}, headers=hdr(auth, "alice")
    ).json()
    assert [parse(x["time"]) for x in after["reports"]] == [dep + k for k in range(10, 30)]
    problem(client.get(f"/operations/{op['id']}/telemetry", headers=hdr(auth, "bob")), 403)


def test_a_deviation_is_nonconforming_with_off_nominal_volumes_then_back_to_activated(env):
    client, auth, c = env
    op = activate(client, auth, accepted(client, auth, c))
    dep = parse(op["departure"])
    assert post(client, auth, op, [nominal(op, dep + k) for k in range(10)]).json()["state"] == "Activated"
    before = lock_counts(client, "flight.telemetry")
    # 150 m south: the route heads south, so north would put it back on its pad (in the grace)
    r = post(client, auth, op, [nominal(op, dep + 10, north_m=-150.0)]).json()
    assert r["state"] == "Nonconforming"
    assert {v["kind"] for v in r["violations"]} & {"outside_volume", "schedule"}
    # published to peers with its off-nominal volume around the aircraft
    uss = hdr(auth, "uss-b", SCOPE_STRATEGIC_COORDINATION)
    d = client.get(f"/uss/v1/operational_intents/{op['id']}", headers=uss)
    assert d.status_code == 200, d.text
    oi = ImplicitDict.parse(d.json(), f3548.GetOperationalIntentDetailsResponse).operational_intent
    assert oi.reference.state == "Nonconforming" and oi.reference.ovn == r["ovn"]
    assert oi.details.volumes and len(oi.details.off_nominal_volumes) == 1
    from shapely.geometry import Point, Polygon

    off = oi.details.off_nominal_volumes[0]
    ring = Polygon([(v.lng, v.lat) for v in off.volume.outline_polygon.vertices])
    p = nominal(op, dep + 10, north_m=-150.0)
    assert ring.contains(Point(p["lon"], p["lat"]))
    # the planner sees it at once: an obstacle of this operation in the airspace view
    with c.ctx.uow() as uow:
        c.ctx.view.sync(uow, uow.state.peek())
    obs = c.ctx.view.index.obstacles(op["id"])
    assert any(o.footprint.area > 3e5 for o in obs)  # the off-nominal disc (radius >= 15 x 60 m)
    # telemetry of the off-nominal intent for peers
    t = client.get(f"/uss/v1/operational_intents/{op['id']}/telemetry", headers=uss)
    assert t.status_code == 200, t.text
    tel = ImplicitDict.parse(t.json(), f3548.GetOperationalIntentTelemetryResponse)
    assert abs(tel.telemetry.position.latitude - p["lat"]) < 1e-9
    # back on the route and on time: Activated, the off-nominal volume is gone
    back = post(client, auth, op, [nominal(op, dep + 11)]).json()
    assert back["state"] == "Activated" and back["violations"] == []
    oi = client.get(f"/uss/v1/operational_intents/{op['id']}", headers=uss).json()["operational_intent"]
    assert oi["reference"]["state"] == "Activated" and oi["details"]["off_nominal_volumes"] == []
    problem(client.get(f"/uss/v1/operational_intents/{op['id']}/telemetry", headers=uss), 409)
    events = client.get(f"/operations/{op['id']}/events", headers=hdr(auth, "alice")).json()["events"]
    states = [e["payload"]["to"] for e in events if e["kind"] == "state"]
    assert states == ["Activated", "Nonconforming", "Activated"]
    assert any(e["kind"] == "conformance" for e in events)
    # the two state-changing batches took the airspace lock: its wait and its hold, by use case
    after = lock_counts(client, "flight.telemetry")
    assert after[0] - before[0] >= 2 and after[1] - before[1] >= 2, (before, after)


def test_long_nonconformance_becomes_contingent(env):
    client, auth, c = env
    op = activate(client, auth, accepted(client, auth, c))
    dep = parse(op["departure"])
    r = post(client, auth, op, [nominal(op, dep + k, north_m=200.0) for k in range(0, 25)]).json()
    assert r["state"] == "Contingent"  # CONFORMANCE_CONTINGENT_AFTER_S = 20 in this test
    oi = client.get(
        f"/uss/v1/operational_intents/{op['id']}", headers=hdr(auth, "uss-b", SCOPE_STRATEGIC_COORDINATION)
    ).json()["operational_intent"]
    assert oi["reference"]["state"] == "Contingent"
    assert oi["details"]["volumes"] == [] and oi["details"]["off_nominal_volumes"]
    # a conforming report does not bring a Contingent flight back
    assert post(client, auth, op, [nominal(op, dep + 26)]).json()["state"] == "Contingent"


def test_bad_batches_are_refused_whole(env):
    client, auth, c = env
    op = activate(client, auth, accepted(client, auth, c))
    dep = parse(op["departure"])
    good = nominal(op, dep + 1)
    cases = [
        [good, {**nominal(op, dep + 2), "lon": 200.0}],
        [good, {**nominal(op, dep + 2), "lat": -91.0}],
        [good, nominal(op, time.time() + 7200.0)],  # far future
        [good, nominal(op, dep - 3 * 86400.0)],  # before the operation's life
        [good, {**nominal(op, dep + 2), "altitude_m": 1e9}],
        [],
        [nominal(op, dep + k) for k in range(1001)],  # batch too large (CONFORMANCE_MAX_BATCH)
    ]
    for reports in cases:
        problem(post(client, auth, op, reports), 422)
    nan = json.dumps({"reports": [good, {**nominal(op, dep + 2), "altitude_m": float("nan")}]})
    r = client.post(
        f"/operations/{op['id']}/telemetry",
        content=nan,
        headers={**hdr(auth, "alice"), "Content-Type": "application/json"},
    )
    assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json"), r.text
    problem(post(client, auth, op, [good], owner="bob"), 403)
    problem(
        client.post(
            f"/operations/{uuid.uuid4()}/telemetry", json={"reports": [good]}, headers=hdr(auth, "alice")
        ),
        404,
    )
    idle = accepted(client, auth, c, departs_in_s=600.0)  # a later departure: the pad at "0" is busy
    problem(post(client, auth, idle, [nominal(idle, parse(idle["departure"]))]), 409)  # not activated
    got = client.get(f"/operations/{op['id']}/telemetry", headers=hdr(auth, "alice")).json()
    assert got["reports"] == []


def test_end_frees_the_volumes_and_stops_telemetry(env):
    client, auth, c = env
    op = activate(client, auth, accepted(client, auth, c))
    problem(
        client.post(f"/operations/{op['id']}/end", params={"ovn": "stale"}, headers=hdr(auth, "alice")), 409
    )
    problem(
        client.post(f"/operations/{op['id']}/end", params={"ovn": op["ovn"]}, headers=hdr(auth, "bob")), 403
    )
    r = client.post(f"/operations/{op['id']}/end", params={"ovn": op["ovn"]}, headers=hdr(auth, "alice"))
    assert r.status_code == 200 and r.json()["state"] == "Ended", r.text
    with c.ctx.uow() as uow:
        assert uow.volumes.of(uuid.UUID(op["id"])) == []
    problem(post(client, auth, op, [nominal(op, parse(op["departure"]))]), 409)
    problem(
        client.get(
            f"/uss/v1/operational_intents/{op['id']}", headers=hdr(auth, "u", SCOPE_STRATEGIC_COORDINATION)
        ),
        404,
    )


def test_a_silent_flight_becomes_nonconforming_then_contingent(env):
    client, auth, c = env
    from app.services.flight.gap_monitor import check_silent
    from app.services.records.operations import VolumeKind

    op = activate(client, auth, accepted(client, auth, c))
    dep = parse(op["departure"])
    post(client, auth, op, [nominal(op, dep + k) for k in range(5)])
    assert check_silent(c.ctx, now=dep + 8.0) == 0  # 4 s of silence: within CONFORMANCE_MAX_GAP_S
    assert check_silent(c.ctx, now=dep + 20.0) == 1
    got = client.get(f"/operations/{op['id']}", headers=hdr(auth, "alice")).json()
    assert got["state"] == "Nonconforming"
    events = client.get(f"/operations/{op['id']}/events", headers=hdr(auth, "alice")).json()["events"]
    gaps = [v for e in events if e["kind"] == "conformance" for v in e["payload"]["violations"]]
    assert gaps and gaps[0]["kind"] == "gap"
    assert check_silent(c.ctx, now=dep + 45.0) == 1  # 25 s Nonconforming > CONFORMANCE_CONTINGENT_AFTER_S
    assert client.get(f"/operations/{op['id']}", headers=hdr(auth, "alice")).json()["state"] == "Contingent"
    assert check_silent(c.ctx, now=dep + 50.0) == 0  # its off-nominal volume still covers the horizon
    with c.ctx.uow() as uow:
        before = uow.volumes.of(uuid.UUID(op["id"]), VolumeKind.OFF_NOMINAL)
    assert check_silent(c.ctx, now=dep + 90.0) == 1  # renewed before it runs out, grown by the silence
    with c.ctx.uow() as uow:
        after = uow.volumes.of(uuid.UUID(op["id"]), VolumeKind.OFF_NOMINAL)
    assert after[0].time_end > before[0].time_end and after[0].footprint.area > before[0].footprint.area


def _on_pad(op: dict, t: float) -> dict:
    """A report of the aircraft waiting at its origin at time t."""
    return {**nominal(op, parse(op["departure"])), "time": iso(t), "ground_speed_mps": 0.0}


def test_a_silent_flight_on_the_pad_is_nonconforming_at_departure_plus_max_gap_not_before(env):
    client, auth, c = env
    from app.services.flight.gap_monitor import check_silent

    op = activate(client, auth, accepted(client, auth, c))  # departs in about 120 s
    dep = parse(op["departure"])
    for now in (dep - 60.0, dep, dep + 10.0):  # 60 s, 120 s, 130 s after the activation: on the pad
        assert check_silent(c.ctx, now=now) == 0
    assert client.get(f"/operations/{op['id']}", headers=hdr(auth, "alice")).json()["state"] == "Activated"
    assert check_silent(c.ctx, now=dep + 11.0) == 1  # CONFORMANCE_MAX_GAP_S = 10 after the departure
    events = client.get(f"/operations/{op['id']}/events", headers=hdr(auth, "alice")).json()["events"]
    change = [e["payload"] for e in events if e["kind"] == "state"][-1]
    assert change["to"] == "Nonconforming" and "since the departure" in change["reason"]
    [gap] = [v for e in events if e["kind"] == "conformance" for v in e["payload"]["violations"]]
    assert gap["kind"] == "gap" and gap["phase"] == "pad"


def test_pad_reports_conform_and_a_flight_that_never_takes_off_is_not_departed(env):
    client, auth, c = env
    op = activate(client, auth, accepted(client, auth, c))
    dep = parse(op["departure"])
    r = post(client, auth, op, [_on_pad(op, dep - 20.0 + k) for k in range(20)]).json()
    assert r["state"] == "Activated" and r["violations"] == []  # before any OV is valid
    r = post(client, auth, op, [_on_pad(op, dep + k) for k in range(11)]).json()
    assert r["state"] == "Activated"  # in the take-off disc within CONFORMANCE_DEPARTURE_GRACE_S
    r = post(client, auth, op, [_on_pad(op, dep + 11.0)]).json()
    assert r["state"] == "Nonconforming"
    assert [v["kind"] for v in r["violations"]] == ["not_departed"]
    events = client.get(f"/operations/{op['id']}/events", headers=hdr(auth, "alice")).json()["events"]
    change = [e["payload"] for e in events if e["kind"] == "state"][-1]
    assert change["to"] == "Nonconforming" and change["reason"].startswith("not departed")
    got = client.get(f"/operations/{op['id']}", headers=hdr(auth, "alice")).json()
    assert got["state"] == "Nonconforming"


def test_contingent_cannot_be_brought_back_and_says_so(env):
    client, auth, c = env
    op = activate(client, auth, accepted(client, auth, c))
    dep = parse(op["departure"])
    r = post(client, auth, op, [nominal(op, dep + k, north_m=200.0) for k in range(0, 25)]).json()
    assert r["state"] == "Contingent"
    events = client.get(f"/operations/{op['id']}/events", headers=hdr(auth, "alice")).json()["events"]
    change = [e["payload"] for e in events if e["kind"] == "state"][-1]
    assert change["to"] == "Contingent" and "Contingent is final" in change["reason"]
    assert "/end" in change["reason"]
    back = client.put(
        f"/operations/{op['id']}/f3548_state",
        json={"state": "Activated", "ovn": r["ovn"]},
        headers=hdr(auth, "alice"),
    )
    assert back.status_code == 409 and "Contingent is final" in back.json()["detail"], back.text


def test_events_stream_is_the_callers_and_resumes_after_last_event_id(env):
    client, auth, c = env
    op = activate(client, auth, accepted(client, auth, c))
    dep = parse(op["departure"])
    post(client, auth, op, [nominal(op, dep + 1, north_m=150.0)])
    r = client.get("/events", params={"once": "true"}, headers=hdr(auth, "alice"))
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
    ids = [int(line[3:].strip()) for line in r.text.splitlines() if line.startswith("id:")]
    kinds = [line[6:].strip() for line in r.text.splitlines() if line.startswith("event:")]
    assert len(ids) >= 3 and ids == sorted(ids) and "state" in kinds and "conformance" in kinds
    data = [json.loads(line[5:]) for line in r.text.splitlines() if line.startswith("data:")]
    assert {d["operation_id"] for d in data} == {op["id"]}
    rest = client.get(
        "/events", params={"once": "true"}, headers={**hdr(auth, "alice"), "Last-Event-ID": str(ids[0])}
    )
    assert [int(x[3:]) for x in rest.text.splitlines() if x.startswith("id:")] == ids[1:]
    other = client.get("/events", params={"once": "true"}, headers=hdr(auth, "bob"))
    assert "id:" not in other.text


def test_the_contract_and_the_operation_state_their_flight_model(env):
    client, auth, c = env
    op = accepted(client, auth, c)
    fm = op["flight_model"]
    assert fm["schedule_keeping"] is True and fm["along_track_tolerance_m"] > 0
    assert fm["initial_radius_m"] >= 0 and 0.5 <= fm["inclusion"] < 1
    contract = client.get(f"/operations/{op['id']}/contract", headers=hdr(auth, "alice")).json()
    assert contract["flight_model"] == fm
