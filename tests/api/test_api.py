"""The HTTP API in-process (FastAPI TestClient) against the real PostGIS test database.

No worker runs here: these tests cover planning, storage, validation and errors. The contract flow with
real workers is in tests/integration.
"""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from shapely.geometry import LineString, shape

from tests.conftest import REPO
from tests.timeutil import at, iso, iso_ms

T0 = at(hours=24)  # departures a day ahead (inside the plan horizon), on a whole minute
T = iso(T0)
T5 = iso(T0 + 300)
INTENT = {
    "origin": "0",
    "destination": "2",
    "earliest_departure": T,
    "latest_departure": T5,
    "cruise_speed_mps": 15,
}


@pytest.fixture
def client(container):
    from app.api.app import create_app

    with TestClient(create_app(container=container)) as c:
        yield c


def assert_problem(r, status: int) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert body["status"] == status and body["title"]
    return body


def test_the_issue_request_is_planned_with_route_and_job(client):
    r = client.post("/operations", json=INTENT)
    assert r.status_code == 202, r.text
    op = r.json()
    assert op["state"] == "Planned"
    assert op["route"]["type"] == "LineString" and len(op["route"]["coordinates"]) >= 2
    assert op["departure"] == iso_ms(T0)
    assert op["origin"]["vertiport"] == "0" and op["destination"]["vertiport"] == "2"
    assert op["job"]["href"] == f"/jobs/{op['job']['id']}"
    assert op["contract"] is None
    job = client.get(op["job"]["href"]).json()
    assert job["state"] == "todo" and job["stage"] == "queued" and job["operation_state"] == "Planned"
    assert client.get(f"/operations/{op['id']}").json()["ovn"] == op["ovn"]
    listed = client.get("/operations", params={"state": "Planned"}).json()["operations"]
    assert [o["id"] for o in listed] == [op["id"]]
    # the reservation is stored and found by a 4D query around the origin at departure time
    lon, lat = op["route"]["coordinates"][0]
    vols = client.get(
        "/volumes",
        params={
            "bbox": f"{lon - 0.001},{lat - 0.001},{lon + 0.001},{lat + 0.001}",
            "time_start": T,
            "time_end": iso(T0 + 30),
            "kind": "reservation",
        },
    ).json()
    assert {f["properties"]["operation_id"] for f in vols["features"]} == {op["id"]}
    later = client.get(
        "/volumes",
        params={
            "bbox": f"{lon - 0.001},{lat - 0.001},{lon + 0.001},{lat + 0.001}",
            "time_start": iso(T0 + 86400),
            "time_end": iso(T0 + 90000),
        },
    ).json()
    assert later["features"] == []


def test_a_second_identical_intent_avoids_the_first_reservation(client):
    first = client.post("/operations", json=INTENT).json()
    second = client.post("/operations", json=INTENT).json()
    assert first["state"] == "Planned"
    same = (
        second["state"] == "Planned"
        and second["departure"] == first["departure"]
        and second["route"]["coordinates"] == first["route"]["coordinates"]
    )
    assert not same, "the second intent ignored the first one's reservation"


def test_cancel_frees_the_reservation_and_cannot_be_repeated(client):
    op = client.post("/operations", json=INTENT).json()
    r = client.delete(f"/operations/{op['id']}")
    assert r.status_code == 200 and r.json()["state"] == "Cancelled"
    assert client.get("/volumes", params={"bbox": "-77.2,38.7,-76.9,39.0"}).json()["features"] == []
    assert client.get(f"/jobs/{op['job']['id']}").json()["state"] == "cancelled"
    assert_problem(client.delete(f"/operations/{op['id']}"), 409)
    again = client.post("/operations", json=INTENT).json()
    assert again["departure"] == op["departure"] and again["route"] == op["route"]


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"origin": "99"}, "unknown vertiport '99'"),
        ({"earliest_departure": T[:-1]}, "timezone"),
        ({"latest_departure": iso(T0 - 3600)}, "latest_departure"),
        (
            {
                "earliest_departure": iso(at(hours=24 * 40)),
                "latest_departure": iso(at(hours=24 * 40, seconds=300)),
            },
            "latest_departure is more than 30 days ahead",
        ),
        ({"destination": "0"}, "destination: the same place as the origin"),
        ({"cruise_speed_mps": -3}, "cruise_speed_mps"),
        ({"origin": {"lon": -10.0, "lat": 10.0}}, "outside the operational bounds"),
        ({"altitude_lower_m": 200, "altitude_upper_m": 100}, "altitude_lower_m"),
        ({"surprise": 1}, "surprise"),
        ({"monte_carlo": {"aircraft": 1}}, "aircraft"),
    ],
)
def test_bad_intents_get_422_problem_json(client, change, needle):
    body = assert_problem(client.post("/operations", json={**INTENT, **change}), 422)
    assert any(needle in p for p in body["problems"]), body


def test_a_trip_between_two_equal_points_is_refused(client, dc_doc):
    port = next(f for f in dc_doc["features"] if f["properties"].get("kind") == "vertiport")
    lon, lat = port["geometry"]["coordinates"]
    here = {"lon": lon, "lat": lat}
    body = assert_problem(
        client.post("/operations", json={**INTENT, "origin": here, "destination": here}), 422
    )
    assert any("same place as the origin" in p for p in body["problems"]), body
    assert client.get("/operations").json()["operations"] == []


def test_the_plan_horizon_is_a_setting(client, container):
    """``LIMITS_MAX_PLAN_HORIZON_DAYS`` decides: 3 days ahead is refused under a 2-day horizon."""
    container.settings.limits.max_plan_horizon_days = 2
    late = {
        **INTENT,
        "earliest_departure": iso(at(hours=72)),
        "latest_departure": iso(at(hours=72, seconds=60)),
    }
    body = assert_problem(client.post("/operations", json=late), 422)
    assert any("more than 2 days ahead" in p for p in body["problems"]), body
    assert client.post("/operations", json=INTENT).status_code == 202


def test_malformed_bodies_and_unknown_ids(client):
    r = client.post("/operations", content=b"{not json", headers={"content-type": "application/json"})
    assert_problem(r, 422)
    assert_problem(client.post("/operations", json=[1, 2]), 422)
    assert_problem(client.get("/operations/00000000-0000-0000-0000-000000000000"), 404)
    assert_problem(client.get("/operations/not-a-uuid"), 422)
    assert_problem(client.get("/operations/00000000-0000-0000-0000-000000000000/contract"), 404)
    assert_problem(client.get("/jobs/987654321"), 404)
    assert_problem(client.get("/nowhere"), 404)
    assert_problem(client.post("/operations", params={"wait": "true", "timeout": "100000"}, json=INTENT), 422)


@pytest.mark.parametrize(
    "params",
    [
        {},
        {"bbox": "1,2,3"},
        {"bbox": "3,3,1,1"},
        {"bbox": "a,b,c,d"},
        {"bbox": "0,0,1,1", "polygon": "0,0,1,0,1,1"},
        {"polygon": "0,0,1,0"},
        {"bbox": "-77.2,38.7,-76.9,39.0", "time_start": "tomorrow"},
        {"bbox": "-77.2,38.7,-76.9,39.0", "time_start": T5, "time_end": T},
        {"bbox": "-200,0,1,1"},
        {"bbox": "-77.2,38.7,-76.9,39.0", "kind": "dream"},
    ],
)
def test_bad_volume_queries_get_422(client, params):
    assert_problem(client.get("/volumes", params=params), 422)


def test_airspace_import_reports_every_problem(client, dc_doc):
    broken = json.loads(json.dumps(dc_doc))
    vps = [f for f in broken["features"] if f["properties"].get("kind") == "vertiport"]
    vps[0]["geometry"]["coordinates"] = [10.0, 10.0]
    vps[1]["properties"]["id"] = vps[2]["properties"]["id"]
    body = assert_problem(client.put("/airspace", json=broken), 422)
    assert len(body["problems"]) >= 2
    assert any("outside the operational bounds" in p for p in body["problems"])
    assert any("duplicate id" in p for p in body["problems"])
    assert_problem(client.put("/airspace", json={"type": "Feature"}), 422)
    # the airspace in force is unchanged and can be re-imported
    assert client.get("/airspace").json()["name"] == "washington-dc"
    r = client.put("/airspace", json=dc_doc)
    assert r.status_code == 200 and r.json()["vertiports"] == [str(i) for i in range(10)]


def test_constraints_are_respected_by_planning_and_removable(client):
    straight = client.post("/operations", json=INTENT).json()
    line = LineString(straight["route"]["coordinates"])
    client.delete(f"/operations/{straight['id']}")
    mid = line.interpolate(0.5, normalized=True)
    square = mid.buffer(0.004, cap_style="square")
    body = {
        "name": "fire",
        "geometry": json.loads(json.dumps(square.__geo_interface__)),
        "time_start": iso(T0 - 3600),
        "time_end": iso(T0 + 7200),
    }
    body["geometry"]["coordinates"] = [[list(p) for p in ring] for ring in body["geometry"]["coordinates"]]
    r = client.post("/constraints", json=body)
    assert r.status_code == 201, r.text
    cid = r.json()["id"]
    assert [f["id"] for f in client.get("/constraints").json()["features"]] == [cid]
    geojson = [r, client.get("/constraints"), client.get(f"/constraints/{cid}"), client.get("/airspace")]
    assert {g.headers["content-type"] for g in geojson} == {"application/geo+json"}
    around = client.post("/operations", json=INTENT).json()
    assert around["state"] == "Planned"
    assert not LineString(around["route"]["coordinates"]).intersects(shape(body["geometry"]))
    client.delete(f"/operations/{around['id']}")
    assert client.delete(f"/constraints/{cid}").status_code == 204
    assert_problem(client.get(f"/constraints/{cid}"), 404)
    assert_problem(client.delete(f"/constraints/{cid}"), 404)
    back = client.post("/operations", json=INTENT).json()
    assert back["route"] == straight["route"]
    bad = {**body, "time_end": iso(T0 - 7200)}
    assert_problem(client.post("/constraints", json=bad), 422)


def test_health_and_readiness_without_workers(client):
    assert client.get("/healthz").json()["status"] == "ok"
    r = client.get("/readyz")
    assert r.status_code == 503
    assert r.json()["checks"] == {"database": "ok", "migrations": "ok", "workers": 0}


def test_committed_openapi_document_is_current():
    from app.api.openapi import openapi_document

    committed = json.loads((REPO / "openapi" / "openapi.json").read_text())
    assert committed == json.loads(json.dumps(openapi_document())), "run `make openapi` and commit the result"


def test_the_openapi_document_states_the_geojson_media_type_the_routes_answer():
    """Routes answering GeoJSON declare application/geo+json, and only it (not also application/json)."""
    from app.api.openapi import openapi_document

    content = {
        (path, method): set(answer.get("content", {}))
        for path, item in openapi_document()["paths"].items()
        for method, op in item.items()
        for code, answer in op["responses"].items()
        if code in ("200", "201") and "application/geo+json" in answer.get("content", {})
    }
    assert ("/volumes", "get") in content and ("/operations/{operation_id}/contract", "get") in content
    assert {k: v for k, v in content.items() if v != {"application/geo+json"}} == {}
