"""uss_qualifier's planning-side steps, replayed over HTTP against the running service (real PostGIS).

FlightIntentValidation, ConflictHigherPriority and ConflictEqualPriorityNotPermitted
(../shared/interfaces/uss_qualifier/*.md), step by step as those documents say, with the service as the
tested USS. What needs a DSS is replaced: the control USS's flights reach us as F3548 notifications,
and "validate sharing" reads our DSS-shaped query and the F3548 details endpoint. Requests are built
only from ``uas-standards`` types; every response is validated against the shared YAML (0 schema errors,
or the call fails). Test names follow the scenarios' test cases.
"""

from __future__ import annotations

import uuid

import pytest

from app.api.auth import (
    SCOPE_FLIGHT_PLANNING_PLAN,
    SCOPE_FLIGHT_PLANNING_TEST,
    SCOPE_STRATEGIC_COORDINATION,
    AuthSettings,
    mint_dev_token,
)
from tests.integration.flight_planning_driver import (
    ControlUss,
    Driver,
    f3548_volume,
    flight_plan,
    fp_volume,
    now,
)

pytestmark = [pytest.mark.db]

DRIVER_SCOPES = (SCOPE_FLIGHT_PLANNING_PLAN, SCOPE_FLIGHT_PLANNING_TEST, SCOPE_STRATEGIC_COORDINATION)
HOUR = 3600.0


@pytest.fixture
def uss(processes, tmp_path):
    """(driver, control USS) against one API process in AUTH_MODE=dev."""
    keys = tmp_path / "keys"
    base = processes.api(
        AUTH_MODE="dev", AUTH_DEV_KEY_DIR=str(keys), USS_ALLOW_SAME_PRIORITY_CONFLICTS="false"
    )
    settings = AuthSettings(mode="dev", dev_key_dir=keys)
    driver = Driver(base, mint_dev_token(settings, "uss_qualifier", DRIVER_SCOPES))
    control = ControlUss(base, mint_dev_token(settings, "control_uss", (SCOPE_STRATEGIC_COORDINATION,)))
    assert driver.status().status == "Ready"  # PrepareFlightPlanners: readiness
    yield driver, control
    print(f"\n{driver.calls} responses checked against the shared YAMLs (a schema error fails the call)")
    driver.close()
    control.close()


def everything(t0: float, t1: float):
    """The 4D extent of every flight of these scenarios (for clear-area and sharing checks)."""
    return f3548_volume(-100.0, 500.0, t0 - 60, t1 + 60, lo=0.0, hi=500.0)


def ids_shared(driver: Driver, t0: float, t1: float) -> list[str]:
    return [oi.reference.id for oi in driver.shared(everything(t0, t1))]


# ==================================================================== FlightIntentValidation


def test_flight_intent_validation(uss):
    driver, _ = uss
    t0 = now() + 60
    t1 = t0 + HOUR
    assert driver.clear_area(fp_volume(-100, 500, t0 - 60, t1 + 60, 0, 500)).outcome.success
    assert ids_shared(driver, t0, t1) == []  # Verify area is clear

    # Attempt to plan invalid flights: Too Far Away Flight (OPIN0030)
    far = now() + 31 * 86400
    r = driver.upsert(str(uuid.uuid4()), flight_plan([fp_volume(0, 100, far, far + HOUR)]))
    assert r.planning_result == "Rejected" and r.flight_plan_status == "NotPlanned"
    assert "OPIN0030" in r.notes

    # Recently Ended Flight: ended 7 s ago (USS0105,1; GEN0100/GEN0105)
    ended = now() - 7
    r = driver.upsert(str(uuid.uuid4()), flight_plan([fp_volume(0, 100, ended - 600, ended)]))
    assert r.planning_result == "Rejected" and r.flight_plan_status == "NotPlanned"
    assert ids_shared(driver, ended - 600, t1) == []  # neither flight was shared

    # Validate transition to Ended state after cancellation: plan Valid Flight, then cancel it
    valid_id = str(uuid.uuid4())
    valid = flight_plan([fp_volume(0, 100, t0, t1)])
    r = driver.upsert(valid_id, valid)
    assert r.planning_result == "Completed" and r.flight_plan_status == "Planned"
    shared = driver.shared(everything(t0, t1))
    assert len(shared) == 1 and shared[0].reference.state == "Accepted"
    assert shared[0].details.off_nominal_volumes == []  # OPIN0015
    # the intent covers the flight's whole area (a superset of basic_information.area) and time
    from shapely.geometry import Polygon

    [asked] = valid.basic_information.area
    [got] = shared[0].details.volumes
    asked_poly = Polygon([(p.lng, p.lat) for p in asked.volume.outline_polygon.vertices])
    got_poly = Polygon([(p.lng, p.lat) for p in got.volume.outline_polygon.vertices])
    assert got_poly.buffer(1e-9).covers(asked_poly)
    assert got.time_start.value.datetime <= asked.time_start.value.datetime
    assert got.time_end.value.datetime >= asked.time_end.value.datetime
    assert got.volume.altitude_lower.value <= asked.volume.altitude_lower.value
    assert got.volume.altitude_upper.value >= asked.volume.altitude_upper.value
    d = driver.delete(valid_id)
    assert d.planning_result == "Completed" and d.flight_plan_status == "Closed"
    assert ids_shared(driver, t0, t1) == []  # OPIN0040: non-discoverable once ended

    # Validate precision of intersection computations (GEN0500): 1.1-cm overlap is a conflict
    r = driver.upsert(valid_id, valid)
    assert r.planning_result == "Completed"
    tiny = flight_plan([fp_volume(100 - 0.011, 200, t0, t1)])
    r = driver.upsert(str(uuid.uuid4()), tiny)
    assert r.planning_result == "Rejected" and r.flight_plan_status == "NotPlanned", r.notes
    assert len(ids_shared(driver, t0, t1)) == 1  # Tiny Overlap Conflict Flight not shared

    # Cleanup: successful flight deletion
    assert driver.delete(valid_id).planning_result == "Completed"
    assert ids_shared(driver, t0, t1) == []


# ==================================================================== ConflictHigherPriority

LOW, HIGH = 10, 20


def flight_boxes(t0, t1):
    """Flight 2 [0,200] m; 2m [0,50]; Flight 1 [150,350]; 1m [180,380]; 1c [30,380] (metres east)."""
    return {
        "2": [f3548_volume(0, 200, t0, t1)],
        "2m": [f3548_volume(0, 50, t0, t1)],
        "1": [fp_volume(150, 350, t0, t1)],
        "1m": [fp_volume(180, 380, t0, t1)],
        "1c": [fp_volume(30, 380, t0, t1)],
    }


def test_conflict_higher_priority(uss):
    driver, control = uss
    t0 = now() + 30
    t1 = t0 + HOUR
    box = flight_boxes(t0, t1)
    flight1, flight2 = str(uuid.uuid4()), str(uuid.uuid4())
    assert ids_shared(driver, t0, t1) == []  # Prerequisites: area is clear

    # Attempt to plan flight in conflict
    control.put(flight2, box["2"], HIGH)  # Plan Flight 2 (control USS)
    r = driver.upsert(flight1, flight_plan(box["1"], priority=LOW))
    assert r.planning_result == "Rejected" and r.flight_plan_status == "NotPlanned", r.notes  # SCD0015
    assert "SCD0015" in r.notes
    assert ids_shared(driver, t0, t1) == []  # Flight 1 not shared
    control.remove(flight2)

    # Attempt to modify planned flight in conflict
    r = driver.upsert(flight1, flight_plan(box["1"], priority=LOW))
    assert r.planning_result == "Completed" and r.flight_plan_status == "Planned"
    [before] = driver.shared(everything(t0, t1))
    since = now() - 1
    pre = driver.notifications(since)  # Retrieve pre-existing notifications
    control.put(flight2, box["2"], HIGH)
    got = driver.notifications(since)  # Retrieve notifications: SCD0095, our user told of Flight 2
    new = [n for n in got.user_notifications if n not in pre.user_notifications]
    assert [n.conflicts for n in new if flight1 in n.message] == ["Single"]
    r = driver.upsert(flight1, flight_plan(box["1m"], priority=LOW))
    assert r.planning_result == "Rejected" and r.flight_plan_status == "Planned", r.notes  # SCD0020
    assert "SCD0020" in r.notes
    [after] = driver.shared(everything(t0, t1))
    assert after.reference.version == before.reference.version  # Flight 1 not modified
    assert after.reference.ovn == before.reference.ovn

    # Attempt to activate flight in conflict (SCD0025)
    r = driver.upsert(flight1, flight_plan(box["1"], usage="InUse", priority=LOW))
    assert r.planning_result == "Rejected" and r.flight_plan_status == "Planned", r.notes
    assert "SCD0025" in r.notes
    [after] = driver.shared(everything(t0, t1))
    assert after.reference.state == "Accepted"

    # Modify activated flight with pre-existing conflict
    control.remove(flight2)
    r = driver.upsert(flight1, flight_plan(box["1"], usage="InUse", priority=LOW))
    assert r.planning_result == "Completed" and r.flight_plan_status == "OkToFly"
    [activated] = driver.shared(everything(t0, t1))
    assert activated.reference.state == "Activated" and activated.reference.id == before.reference.id
    control.put(flight2, box["2"], HIGH)  # Plan Flight 2
    control.put(flight2, box["2"], HIGH, state="Activated")  # Activate Flight 2
    driver.notifications(now() - 60)
    r = driver.upsert(flight1, flight_plan(box["1m"], usage="InUse", priority=LOW))
    assert r.planning_result == "Completed" and r.flight_plan_status == "OkToFly", r.notes  # SCD0030
    [modified] = driver.shared(everything(t0, t1))
    assert modified.reference.id == activated.reference.id  # same operation...
    assert modified.reference.version > activated.reference.version  # ...new version and OVN
    assert modified.reference.ovn != activated.reference.ovn

    # Attempt to modify activated flight into conflict
    control.put(flight2, box["2m"], HIGH, state="Activated")  # Flight 2m clears Flight 1m
    r = driver.upsert(flight1, flight_plan(box["1c"], usage="InUse", priority=LOW))
    assert r.planning_result == "Rejected" and r.flight_plan_status == "OkToFly", r.notes  # SCD0030
    assert "SCD0030" in r.notes
    [kept] = driver.shared(everything(t0, t1))
    assert kept.reference.version == modified.reference.version  # not modified, not removed

    # Cleanup
    assert driver.delete(flight1).flight_plan_status == "Closed"
    control.remove(flight2)
    assert ids_shared(driver, t0, t1) == []


# ==================================================================== ConflictEqualPriorityNotPermitted

EQUAL = 5


def test_conflict_equal_priority_not_permitted(uss):
    driver, control = uss
    t0 = now() + 30
    t1 = t0 + HOUR
    f2 = [f3548_volume(0, 200, t0, t1)]
    f2m = [f3548_volume(0, 100, t0, t1)]
    f1 = [fp_volume(150, 350, t0, t1)]
    f1_longer = [fp_volume(150, 350, t0, t1 + 600)]
    f1c = [fp_volume(200 + 0.011, 350, t0, t1)]  # 1.1 cm clear of Flight 2
    flight1, flight2 = str(uuid.uuid4()), str(uuid.uuid4())
    assert ids_shared(driver, t0, t1) == []

    # Attempt to plan flight into conflict: Flight 2 planned then activated by the control USS
    control.put(flight2, f2, EQUAL)
    control.put(flight2, f2, EQUAL, state="Activated")
    r = driver.upsert(flight1, flight_plan(f1, priority=EQUAL))
    assert r.planning_result == "Rejected" and "SCD0035" in r.notes  # SCD0035
    assert ids_shared(driver, t0, t1) == []

    # Attempt to directly activate conflicting Flight 1 (SCD0045)
    r = driver.upsert(flight1, flight_plan(f1, usage="InUse", priority=EQUAL))
    assert r.planning_result == "Rejected" and r.flight_plan_status == "NotPlanned" and "SCD0045" in r.notes
    assert ids_shared(driver, t0, t1) == []

    # Attempt to modify planned flight into conflict: Flight 1c plans (GEN0500: > 1 cm apart)
    r = driver.upsert(flight1, flight_plan(f1c, priority=EQUAL))
    assert r.planning_result == "Completed" and r.flight_plan_status == "Planned", r.notes
    [planned] = driver.shared(everything(t0, t1))
    r = driver.upsert(flight1, flight_plan(f1, priority=EQUAL))
    assert r.planning_result == "Rejected" and r.flight_plan_status == "Planned" and "SCD0040" in r.notes
    [same] = driver.shared(everything(t0, t1))
    assert same.reference.version == planned.reference.version

    # Attempt to modify activated flight into conflict: activate 1c, then enlarge it (SCD0050)
    r = driver.upsert(flight1, flight_plan(f1c, usage="InUse", priority=EQUAL))
    assert r.planning_result == "Completed" and r.flight_plan_status == "OkToFly"
    [active] = driver.shared(everything(t0, t1))
    r = driver.upsert(flight1, flight_plan(f1, usage="InUse", priority=EQUAL))
    assert r.planning_result == "Rejected" and r.flight_plan_status == "OkToFly" and "SCD0050" in r.notes
    [same] = driver.shared(everything(t0, t1))
    assert same.reference.version == active.reference.version and same.reference.state == "Activated"
    control.remove(flight2)  # Delete Flight 2

    # Modify activated flight with pre-existing conflict
    r = driver.upsert(flight1, flight_plan(f1, usage="InUse", priority=EQUAL))  # Activate Flight 1
    assert r.planning_result == "Completed" and r.flight_plan_status == "OkToFly"
    control.put(flight2, f2m, EQUAL)  # Plan Flight 2m (clear of Flight 1)
    control.put(flight2, f2m, EQUAL, state="Nonconforming", off_nominal=f2)  # declared non-conforming
    r = driver.upsert(flight1, flight_plan(f1_longer, usage="InUse", priority=EQUAL))
    assert r.planning_result in ("Completed", "Rejected", "NotSupported"), r.notes  # never Failed
    assert r.planning_result == "Completed"  # this service: the conflict pre-existed (SCD0050)
    [final] = driver.shared(everything(t0, t1 + 600))
    assert final.reference.state == "Activated"

    # Cleanup
    assert driver.delete(flight1).planning_result == "Completed"
    control.remove(flight2)
    assert ids_shared(driver, t0, t1 + 600) == []


# ==================================================================== interface behaviour


def test_hypothetical_repeated_request_and_off_nominal(uss):
    driver, _ = uss
    t0 = now() + 30
    t1 = t0 + HOUR
    plan_id = str(uuid.uuid4())
    r = driver.upsert(plan_id, flight_plan([fp_volume(0, 100, t0, t1)]), style="Hypothetical")
    assert r.planning_result == "Completed" and r.flight_plan_status == "Planned"
    assert r.as_planned.basic_information.usage_state == "Planned"
    assert ids_shared(driver, t0, t1) == []  # Hypothetical: checks only

    import json

    from uas_standards.interuss.automated_testing.flight_planning.v1 import api as fp

    from tests.spec_validation import f3548_errors, flight_planning_errors

    with_telemetry = flight_plan([fp_volume(0, 100, t0, t1)])
    with_telemetry.telemetry = fp.FlightTelemetry(
        states=[fp.AircraftState(id="s1", timestamp=fp.Time(value=f"{driver_time()}", format="RFC3339"))]
    )
    req = fp.UpsertFlightPlanRequest(
        flight_plan=with_telemetry, execution_style=fp.ExecutionStyle.IfAllowed, request_id=str(uuid.uuid4())
    )
    body = json.loads(json.dumps(req))
    first = driver.upsert_raw(plan_id, body)
    again = driver.upsert_raw(plan_id, body)
    assert first.status_code == again.status_code == 200 and first.json() == again.json()
    assert flight_planning_errors("UpsertFlightPlanResponse", first.json()) == []
    assert first.json()["planning_result"] == "Completed"
    assert "telemetry" not in first.json()["as_planned"]  # not injected, so not as planned
    assert driver.upsert_raw(str(uuid.uuid4()), body).status_code == 409  # same request_id, other plan
    [oi] = driver.shared(everything(t0, t1))

    # the operator reports the UAS off-nominal (InReality): Nonconforming with off-nominal volumes
    r = driver.upsert(plan_id, flight_plan([fp_volume(0, 120, t0, t1)], "InUse", "OffNominal"), "InReality")
    assert r.planning_result == "Completed" and r.flight_plan_status == "OffNominal", r.notes
    [nc] = driver.shared(everything(t0, t1))
    assert nc.reference.id == oi.reference.id and nc.reference.state == "Nonconforming"
    assert len(nc.details.off_nominal_volumes) == 1
    # "Operational intent telemetry retrievable" (USS0105,2): served, or explicitly none (412)
    tel = driver.http.get(f"/uss/v1/operational_intents/{nc.reference.id}/telemetry")
    assert tel.status_code in (200, 412), tel.text
    if tel.status_code == 200:
        assert f3548_errors("GetOperationalIntentTelemetryResponse", tel.json()) == []

    r = driver.upsert(plan_id, flight_plan([fp_volume(0, 120, t0, t1)], "Closed"))
    assert r.planning_result == "Completed" and r.flight_plan_status == "Closed"
    assert ids_shared(driver, t0, t1) == []
    r = driver.http.delete(f"/flight_planning/v1/flight_plans/{uuid.uuid4()}")
    assert r.status_code == 404


# ==================================================================== makeUssReport, scopes, CLI tokens


def test_make_uss_report_is_stored_and_answered_as_utm_yaml_says(processes, tmp_path):
    import json

    import httpx
    import psycopg
    from implicitdict import ImplicitDict, StringBasedDateTime
    from uas_standards.astm.f3548.v21 import api as f3548

    from tests.spec_validation import f3548_errors

    keys = tmp_path / "keys"
    base = processes.api(AUTH_MODE="dev", AUTH_DEV_KEY_DIR=str(keys))
    settings = AuthSettings(mode="dev", dev_key_dir=keys)
    peer = mint_dev_token(settings, "uss_qualifier", (SCOPE_STRATEGIC_COORDINATION,))
    t = f3548.Time(value=StringBasedDateTime(f"{driver_time()}"), format=f3548.TimeFormat.RFC3339)
    report = f3548.ErrorReport(
        exchange=f3548.ExchangeRecord(
            url=f"{base}/uss/v1/operational_intents/{uuid.uuid4()}",
            method="GET",
            headers=["Authorization: Bearer <redacted>"],
            recorder_role=f3548.ExchangeRecordRecorderRole.Client,
            request_time=t,
            response_time=t,
            response_code=500,
            problem="the details did not match the reference",
        )
    )
    body = json.loads(json.dumps(report))
    r = httpx.post(f"{base}/uss/v1/reports", json=body, headers={"Authorization": f"Bearer {peer}"})
    assert r.status_code == 201, r.text
    assert f3548_errors("ErrorReport", r.json()) == []
    answer = ImplicitDict.parse(r.json(), f3548.ErrorReport)
    assert answer.report_id and answer.exchange.problem == "the details did not match the reference"
    with psycopg.connect(processes.url) as conn:
        reporter, stored = conn.execute(
            "SELECT reporter, report FROM uss_reports WHERE report_id = %s", (answer.report_id,)
        ).fetchone()
    assert reporter == "uss_qualifier" and stored["exchange"]["response_code"] == 500
    # no token: 401; a token without any F3548 scope: 403
    assert httpx.post(f"{base}/uss/v1/reports", json=body).status_code == 401
    fp_only = mint_dev_token(settings, "x", (SCOPE_FLIGHT_PLANNING_PLAN,))
    r = httpx.post(f"{base}/uss/v1/reports", json=body, headers={"Authorization": f"Bearer {fp_only}"})
    assert r.status_code == 403


def driver_time() -> str:
    from datetime import UTC, datetime

    return datetime.now(UTC).isoformat().replace("+00:00", "Z")


def test_scopes_and_cli_minted_tokens(processes, tmp_path):
    import os
    import subprocess
    import sys

    import httpx

    from tests.conftest import REPO

    keys = tmp_path / "keys"
    base = processes.api(AUTH_MODE="dev", AUTH_DEV_KEY_DIR=str(keys))

    def cli_token(*scopes: str) -> str:
        args = [sys.executable, "-m", "app", "token", "--subject", "uss_qualifier"]
        for s in scopes:
            args += ["--scope", s]
        env = {**os.environ, "AUTH_MODE": "dev", "AUTH_DEV_KEY_DIR": str(keys)}
        out = subprocess.run(args, capture_output=True, text=True, env=env, cwd=REPO, check=True)
        return out.stdout.strip().splitlines()[-1]

    plan = {"Authorization": f"Bearer {cli_token(SCOPE_FLIGHT_PLANNING_PLAN)}"}
    director = {"Authorization": f"Bearer {cli_token(SCOPE_FLIGHT_PLANNING_TEST)}"}
    assert httpx.get(f"{base}/flight_planning/v1/status", headers=director).status_code == 200
    assert httpx.get(f"{base}/flight_planning/v1/status", headers=plan).status_code == 403
    assert httpx.get(f"{base}/flight_planning/v1/status").status_code == 401
    after = {"after": driver_time()}
    assert (
        httpx.get(f"{base}/flight_planning/v1/user_notifications", params=after, headers=plan).status_code
        == 200
    )
    r = httpx.get(f"{base}/flight_planning/v1/user_notifications", params=after, headers=director)
    assert r.status_code == 403
    r = httpx.get(f"{base}/flight_planning/v1/user_notifications", headers=plan)
    assert r.status_code == 400  # 'after' is required
    t0 = now() + 60
    body = {
        "request_id": str(uuid.uuid4()),
        "execution_style": "IfAllowed",
        "flight_plan": flight_plan([fp_volume(0, 100, t0, t0 + HOUR)]),
    }
    import json

    body = json.loads(json.dumps(body))
    plan_id = str(uuid.uuid4())
    url = f"{base}/flight_planning/v1/flight_plans/{plan_id}"
    assert httpx.put(url, json=body, headers=director).status_code == 403  # PUT needs the plan scope
    r = httpx.put(url, json=body, headers=plan)
    assert r.status_code == 200 and r.json()["planning_result"] == "Completed"
    # DELETE takes either scope: plan (what InterUSS's client sends) or the test director's
    assert httpx.delete(url, headers=plan).status_code == 200
    assert httpx.delete(url, headers=director).status_code == 404


def test_without_an_airspace_planning_fails_and_says_why(uss, processes):
    import psycopg

    driver, _ = uss
    with psycopg.connect(processes.url, autocommit=True) as conn:
        conn.execute("UPDATE airspace_state SET airspace_id = NULL")
    t0 = now() + 60
    r = driver.upsert(str(uuid.uuid4()), flight_plan([fp_volume(0, 100, t0, t0 + HOUR)]))
    assert r.planning_result == "Failed" and r.flight_plan_status == "NotPlanned"
    assert "airspace" in r.notes
    assert driver.clear_area(fp_volume(-100, 500, t0, t0 + HOUR, 0, 500)).outcome.success


def test_a_new_constraint_flags_a_flight_plan_instead_of_replanning_it(uss, processes, tmp_path):
    """The driver's volumes are not a route of ours: an airspace change flags the operation."""
    import httpx

    from app.api.auth import SCOPE_AIRSPACE_WRITE, SCOPE_OPERATIONS_READ

    driver, _ = uss
    vertiport3 = (-77.00631616385789, 38.89772092897395)  # inside the DC scenario
    t0 = now() + 600
    t1 = t0 + HOUR
    plan_id = str(uuid.uuid4())
    r = driver.upsert(plan_id, flight_plan([fp_volume(-50, 50, t0, t1, base=vertiport3)]))
    assert r.planning_result == "Completed", r.notes
    [oi] = driver.shared(f3548_volume(-100, 500, t0, t1, 0, 500, base=vertiport3))
    keys = tmp_path / "keys"
    token = mint_dev_token(
        AuthSettings(mode="dev", dev_key_dir=keys), "city", (SCOPE_AIRSPACE_WRITE, SCOPE_OPERATIONS_READ)
    )
    lon, lat = vertiport3
    d = 0.002
    ring = [
        [lon - d, lat - d],
        [lon + d, lat - d],
        [lon + d, lat + d],
        [lon - d, lat + d],
        [lon - d, lat - d],
    ]
    from tests.timeutil import iso

    body = {
        "name": "fire",
        "geometry": {"type": "Polygon", "coordinates": [ring]},
        "time_start": iso(t0 - 60),
        "time_end": iso(t1 + 60),
    }
    base = str(driver.http.base_url).rstrip("/")
    resp = httpx.post(
        f"{base}/constraints", json=body, headers={"Authorization": f"Bearer {token}"}, timeout=60
    )
    assert resp.status_code == 201, resp.text
    affected = resp.json()["properties"]["affected_operations"]
    mine = [a for a in affected if a["operation_id"] == oi.reference.id]
    assert [a["action"] for a in mine] == ["flagged"], affected
    [still] = driver.shared(f3548_volume(-100, 500, t0, t1, 0, 500, base=vertiport3))
    assert still.reference.state == "Accepted"  # kept, not queued for a re-plan
