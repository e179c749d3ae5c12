"""The F3548 USS surface, auth and input limits through the real app (in-process) on the real PostGIS.

No worker runs here (no contract is fitted): foreign intents, subscriptions, auth, limits. Published
intents of Accepted operations are covered with real workers in tests/integration/test_uss_flow.py.
"""

from __future__ import annotations

import math
import time
import uuid

import pytest
from fastapi.testclient import TestClient
from implicitdict import ImplicitDict
from shapely.geometry import LineString, box, shape
from uas_standards.astm.f3548.v21 import api as f3548

from app.api.auth import (
    SCOPE_AIRSPACE_WRITE,
    SCOPE_OPERATIONS_READ,
    SCOPE_STRATEGIC_COORDINATION,
    AuthSettings,
    mint_dev_token,
)
from app.domain.volume4d import Volume4D, f3548_time

HOUR = 3600.0
# Within F3548's 30-day plan horizon whatever day the suite runs.
T0 = math.floor(time.time() / HOUR) * HOUR + 2 * 86400.0


def iso(t: float) -> str:
    return f3548_time(t)["value"]


def intent(origin="0", dest="2", t0=T0, window_s=300.0) -> dict:
    return {
        "origin": origin,
        "destination": dest,
        "earliest_departure": iso(t0),
        "latest_departure": iso(t0 + window_s),
        "cruise_speed_mps": 15,
    }


def foreign_notification(
    intent_id: str, outline, t0=T0 - 600, t1=T0 + 2 * HOUR, version=1, state="Accepted", priority=0
) -> dict:
    vol = Volume4D(
        outline=tuple(outline), altitude_lower=0.0, altitude_upper=500.0, time_start=t0, time_end=t1
    )
    body = {
        "operational_intent_id": intent_id,
        "operational_intent": {
            "reference": {
                "id": intent_id,
                "manager": "uss-b",
                "uss_availability": "Normal",
                "version": version,
                "state": state,
                "ovn": f"ovn-{version}",
                "time_start": f3548_time(t0),
                "time_end": f3548_time(t1),
                "uss_base_url": "http://uss-b.test",
                "subscription_id": str(uuid.uuid4()),
            },
            "details": {"volumes": [vol.to_f3548()], "off_nominal_volumes": [], "priority": priority},
        },
        "subscriptions": [{"subscription_id": str(uuid.uuid4()), "notification_index": 1}],
    }
    ImplicitDict.parse(body, f3548.PutOperationalIntentDetailsParameters)  # we send the standard's shape
    return body


@pytest.fixture
def client(container):
    from app.api.app import create_app

    with TestClient(create_app(container=container)) as c:
        yield c


def assert_problem(r, status: int, needle: str = "") -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["status"] == status
    assert needle in r.text, r.text
    return body


def route_of(op: dict) -> LineString:
    return shape(op["route"])


def test_a_foreign_intent_becomes_an_obstacle_and_its_deletion_frees_the_space(client):
    first = client.post("/operations", json=intent()).json()
    direct = route_of(first)
    assert client.delete(f"/operations/{first['id']}").status_code == 200
    # another USS's intent sits on the middle of the direct route for the whole window
    mid = direct.interpolate(0.5, normalized=True)
    block = box(mid.x - 0.004, mid.y - 0.004, mid.x + 0.004, mid.y + 0.004)  # about 700 m x 900 m
    fid = str(uuid.uuid4())
    r = client.post("/uss/v1/operational_intents", json=foreign_notification(fid, block.exterior.coords[:-1]))
    assert r.status_code == 204, r.text
    detour = client.post("/operations", json=intent()).json()
    assert detour["state"] == "Planned"
    assert not route_of(detour).intersects(block)
    assert route_of(detour).length > direct.length
    assert client.delete(f"/operations/{detour['id']}").status_code == 200
    # a stale (older) version is ignored; the deletion (no operational_intent) frees the space
    old = foreign_notification(fid, block.exterior.coords[:-1], version=0)
    assert client.post("/uss/v1/operational_intents", json=old).status_code == 204
    gone = {"operational_intent_id": fid, "subscriptions": []}
    ImplicitDict.parse(gone, f3548.PutOperationalIntentDetailsParameters)
    assert client.post("/uss/v1/operational_intents", json=gone).status_code == 204
    again = client.post("/operations", json=intent()).json()
    assert route_of(again).length == pytest.approx(direct.length, rel=1e-6)


def test_unknown_or_unpublished_intents_are_404(client):
    assert_problem(client.get(f"/uss/v1/operational_intents/{uuid.uuid4()}"), 404)
    planned = client.post("/operations", json=intent()).json()
    assert_problem(client.get(f"/uss/v1/operational_intents/{planned['id']}"), 404, "not published")
    assert_problem(client.get("/uss/v1/operational_intents/not-a-uuid"), 422)


def area(lon0=-77.06, lat0=38.83, d=0.05, t0=T0 - HOUR, t1=T0 + HOUR) -> dict:
    return Volume4D(
        outline=((lon0, lat0), (lon0 + d, lat0), (lon0 + d, lat0 + d), (lon0, lat0 + d)),
        altitude_lower=0.0,
        altitude_upper=300.0,
        time_start=t0,
        time_end=t1,
    ).to_f3548()


def test_reference_query_has_the_dss_shape(client):
    r = client.post("/dss/v1/operational_intent_references/query", json={"area_of_interest": area()})
    assert r.status_code == 200, r.text
    parsed = ImplicitDict.parse(r.json(), f3548.QueryOperationalIntentReferenceResponse)
    assert parsed.operational_intent_references == []  # nothing is Accepted without a worker
    assert_problem(
        client.post("/dss/v1/operational_intent_references/query", json={}), 422, "area_of_interest"
    )


def test_subscriptions_put_update_and_delete(client):
    sid = str(uuid.uuid4())
    body = {"extents": area(), "uss_base_url": "http://uss-b.test", "notify_for_operational_intents": True}
    r = client.put(f"/subscriptions/{sid}", json=body)
    assert r.status_code == 200, r.text
    got = ImplicitDict.parse(r.json(), f3548.PutSubscriptionResponse)
    assert got.subscription.id == sid and got.subscription.version == "1"
    assert got.subscription.uss_base_url == "http://uss-b.test"
    r = client.put(f"/subscriptions/{sid}", params={"version": 1}, json=body)
    assert r.json()["subscription"]["version"] == "2"
    assert_problem(client.put(f"/subscriptions/{sid}", params={"version": 1}, json=body), 409, "version")
    r = client.delete(f"/subscriptions/{sid}")
    assert r.status_code == 200
    ImplicitDict.parse(r.json(), f3548.DeleteSubscriptionResponse)
    assert_problem(client.delete(f"/subscriptions/{sid}"), 404)


def _square(n: int, lon0=-77.05, lat0=38.85, r=0.01) -> list[dict]:
    return [
        {"lng": lon0 + r * math.cos(2 * math.pi * k / n), "lat": lat0 + r * math.sin(2 * math.pi * k / n)}
        for k in range(n)
    ]


def _with(d: dict, path: list, value) -> dict:
    import copy

    out = copy.deepcopy(d)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


BOW_TIE = [
    {"lng": -77.05, "lat": 38.85},
    {"lng": -77.0, "lat": 38.9},
    {"lng": -77.0, "lat": 38.85},
    {"lng": -77.05, "lat": 38.9},
]


@pytest.mark.parametrize(
    ("path", "value", "needle"),
    [
        (["volume", "outline_polygon", "vertices"], BOW_TIE, "intersects itself"),
        (["volume", "outline_polygon", "vertices"], BOW_TIE[:2], "at least 3"),
        (["volume", "outline_polygon", "vertices"], _square(10_001), "10000"),
        (["volume", "outline_polygon", "vertices", 0, "lat"], 95.0, "less than or equal to 90"),
        (["volume", "outline_polygon", "vertices", 0, "lng"], -181.0, "greater than or equal to -180"),
        (["volume", "altitude_lower", "value"], 400.0, "must be below altitude_upper"),
        (["volume", "altitude_upper", "units"], "FT", "units"),
        (["time_end", "value"], iso(T0 - 2 * HOUR), "time_end must be after time_start"),
        (["time_start", "value"], "2027-13-45T10:00:00Z", "RFC 3339"),
    ],
)
def test_bad_areas_are_4xx_problems(client, path, value, needle):
    bad = _with(area(), path, value)
    r = client.post("/dss/v1/operational_intent_references/query", json={"area_of_interest": bad})
    assert_problem(r, 422, needle)


def test_area_limit_plan_horizon_and_past_volumes(client):
    huge = area(lon0=-78.0, lat0=38.0, d=1.0)  # about 9,600 km^2 > the 2,500 km^2 default
    r = client.post("/dss/v1/operational_intent_references/query", json={"area_of_interest": huge})
    assert_problem(r, 422, "maximum")
    block = [(-77.05, 38.85), (-77.04, 38.85), (-77.04, 38.86)]
    past = foreign_notification(str(uuid.uuid4()), block, t0=time.time() - 7200, t1=time.time() - 3600)
    assert_problem(client.post("/uss/v1/operational_intents", json=past), 422, "in the past")
    far = foreign_notification(
        str(uuid.uuid4()), block, t0=time.time() + 31 * 86400, t1=time.time() + 32 * 86400
    )
    assert_problem(client.post("/uss/v1/operational_intents", json=far), 422, "30 days")
    wrong_id = foreign_notification(str(uuid.uuid4()), block)
    wrong_id["operational_intent_id"] = str(uuid.uuid4())
    assert_problem(client.post("/uss/v1/operational_intents", json=wrong_id), 422, "reference.id")
    contingent = foreign_notification(str(uuid.uuid4()), block, state="Contingent")
    assert_problem(client.post("/uss/v1/operational_intents", json=contingent), 422, "off_nominal")


def test_operation_limits(client):
    past = intent(t0=time.time() - 3 * HOUR)
    assert_problem(client.post("/operations", json=past), 422, "in the past")
    assert_problem(
        client.post("/operations", json={**intent(), "origin": "no-such-port"}), 422, "no-such-port"
    )
    band = {**intent(), "altitude_lower_m": 200, "altitude_upper_m": 100}
    assert_problem(client.post("/operations", json=band), 422, "altitude")


def test_bodies_over_the_size_limit_are_413(client):
    big = b'{"area_of_interest": ' + b" " * (5 * 1024 * 1024) + b"}"
    r = client.post(
        "/dss/v1/operational_intent_references/query",
        content=big,
        headers={"Content-Type": "application/json"},
    )
    assert_problem(r, 413, "exceeds")


# ------------------------------------------------------------------ real tokens (AUTH_MODE=dev)


@pytest.fixture
def dev(fresh_db, tmp_path):
    from app.api.app import create_app
    from app.bootstrap import build
    from app.settings import DatabaseSettings, Settings

    auth = AuthSettings(mode="dev", dev_key_dir=tmp_path / "keys")
    c = build(Settings(database=DatabaseSettings(url=fresh_db), auth=auth))
    with TestClient(create_app(container=c)) as client:
        yield client, auth
    c.close()


def hdr(auth: AuthSettings, subject: str, *scopes: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {mint_dev_token(auth, subject, scopes or None)}"}


def test_every_endpoint_needs_a_token_except_health(dev):
    client, auth = dev
    for method, path in [
        ("GET", "/operations"),
        ("POST", "/operations"),
        ("GET", "/volumes"),
        ("GET", "/airspace"),
        ("PUT", "/airspace"),
        ("GET", "/constraints"),
        ("GET", f"/uss/v1/operational_intents/{uuid.uuid4()}"),
        ("POST", "/uss/v1/operational_intents"),
        ("POST", "/dss/v1/operational_intent_references/query"),
        ("PUT", f"/subscriptions/{uuid.uuid4()}"),
    ]:
        r = client.request(method, path, json={})
        assert_problem(r, 401, "bearer token is required")
    assert client.get("/healthz").status_code == 200


def test_scopes_are_enforced(dev):
    client, auth = dev
    operator = hdr(auth, "alice")
    uss_b = hdr(auth, "uss-b", SCOPE_STRATEGIC_COORDINATION)
    reader = hdr(auth, "carol", SCOPE_OPERATIONS_READ)
    assert_problem(client.get(f"/uss/v1/operational_intents/{uuid.uuid4()}", headers=operator), 403, "scope")
    assert_problem(client.post("/operations", json=intent(), headers=uss_b), 403, "uam.operations.write")
    assert_problem(client.post("/operations", json=intent(), headers=reader), 403, "uam.operations.write")
    assert_problem(client.put("/airspace", json={}, headers=operator), 403, SCOPE_AIRSPACE_WRITE)
    assert client.get("/operations", headers=reader).status_code == 200
    assert client.get("/constraints", headers=uss_b).status_code == 200
    assert_problem(client.get(f"/uss/v1/operational_intents/{uuid.uuid4()}", headers=uss_b), 404)


def test_the_owner_is_the_token_subject_and_only_it_may_cancel(dev):
    client, auth = dev
    alice, bob = hdr(auth, "alice"), hdr(auth, "bob")
    op = client.post("/operations", json={**intent(), "owner": "mallory"}, headers=alice).json()
    assert op["owner"] == "alice"
    assert_problem(client.delete(f"/operations/{op['id']}", headers=bob), 403, "owner")
    assert_problem(
        client.delete(f"/operations/{op['id']}", params={"ovn": "stale"}, headers=alice), 409, "stale"
    )
    r = client.delete(f"/operations/{op['id']}", params={"ovn": op["ovn"]}, headers=alice)
    assert r.status_code == 200 and r.json()["state"] == "Cancelled"
    assert r.json()["ovn"] != op["ovn"]  # the OVN changes on every modification


def test_only_the_managing_uss_may_change_its_foreign_intent(dev):
    client, auth = dev
    b, c = hdr(auth, "uss-b", SCOPE_STRATEGIC_COORDINATION), hdr(auth, "uss-c", SCOPE_STRATEGIC_COORDINATION)
    fid = str(uuid.uuid4())
    block = [(-77.05, 38.85), (-77.04, 38.85), (-77.04, 38.86)]
    assert (
        client.post(
            "/uss/v1/operational_intents", json=foreign_notification(fid, block), headers=b
        ).status_code
        == 204
    )
    gone = {"operational_intent_id": fid, "subscriptions": []}
    assert_problem(client.post("/uss/v1/operational_intents", json=gone, headers=c), 403, "another USS")
    assert client.post("/uss/v1/operational_intents", json=gone, headers=b).status_code == 204
    sid = str(uuid.uuid4())
    body = {"extents": area(), "uss_base_url": "http://uss-b.test"}
    assert client.put(f"/subscriptions/{sid}", json=body, headers=b).status_code == 200
    assert_problem(client.delete(f"/subscriptions/{sid}", headers=c), 403, "another USS")
