"""Vertiport pads over HTTP (TestClient, real PostGIS, real dev-key tokens): GET /vertiports, the slots of
one vertiport (the caller's own named, others' anonymous), and the 422s for bad pads and bad queries."""

from __future__ import annotations

import copy

import pytest
from fastapi.testclient import TestClient

from app.api.auth import SCOPE_AIRSPACE_WRITE, AuthSettings, mint_dev_token
from tests.timeutil import at, iso

pytestmark = pytest.mark.db

T0 = at(hours=6)


@pytest.fixture
def env(fresh_db, tmp_path):
    from app.api.app import create_app
    from app.bootstrap import build
    from app.settings import DatabaseSettings, Settings

    auth = AuthSettings(mode="dev", dev_key_dir=tmp_path / "keys")
    c = build(Settings(database=DatabaseSettings(url=fresh_db), auth=auth))
    with TestClient(create_app(container=c)) as client:
        yield client, auth
    c.close()


def hdr(auth: AuthSettings, subject: str) -> dict[str, str]:
    scopes = None if subject != "admin" else [SCOPE_AIRSPACE_WRITE]
    return {"Authorization": f"Bearer {mint_dev_token(auth, subject, scopes)}"}


def scenario(dc_doc: dict, **props: object) -> dict:
    doc = copy.deepcopy(dc_doc)
    for f in doc["features"]:
        if f["properties"]["kind"] == "vertiport" and str(f["properties"]["id"]) == "0":
            f["properties"].update(props)
    return doc


def problem(r, status: int) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    return r.json()


@pytest.mark.parametrize(
    ("props", "needle"),
    [
        ({"pads": 0}, "vertiport '0': pads must be an integer"),
        ({"pads": 1.5}, "vertiport '0': pads must be an integer"),
        ({"pads": "two"}, "vertiport '0': pads must be an integer"),
        ({"pads": True}, "vertiport '0': pads must be an integer"),
        ({"movement_s": 0}, "vertiport '0': movement_s must be a number"),
        ({"movement_s": -5}, "vertiport '0': movement_s must be a number"),
        ({"movement_s": "long"}, "vertiport '0': movement_s must be a number"),
    ],
)
def test_bad_pads_get_a_422_naming_the_vertiport(env, dc_doc, props, needle):
    client, auth = env
    r = client.put("/airspace", json=scenario(dc_doc, **props), headers=hdr(auth, "admin"))
    body = problem(r, 422)
    assert any(needle in p for p in body["problems"]), body


def test_vertiports_list_their_pads_and_slots_show_owners_their_own(env, dc_doc):
    client, auth = env
    r = client.put("/airspace", json=scenario(dc_doc, pads=2, movement_s=75), headers=hdr(auth, "admin"))
    assert r.status_code == 200, r.text
    listed = {v["id"]: v for v in client.get("/vertiports", headers=hdr(auth, "bob")).json()["vertiports"]}
    assert len(listed) == 10
    assert listed["0"]["pads"] == 2 and listed["0"]["movement_s"] == 75
    assert listed["2"]["pads"] == 1 and listed["2"]["movement_s"] == 90  # the defaults

    ids = {}
    for owner in ("alice", "bob"):
        body = {
            "origin": "0",
            "destination": "2",
            "earliest_departure": iso(T0),
            "latest_departure": iso(T0 + 300),
            "cruise_speed_mps": 15,
        }
        r = client.post("/operations", json=body, headers=hdr(auth, owner))
        assert r.status_code == 202, r.text
        ids[owner] = r.json()["id"]
    q = {"time_start": iso(T0 - 60), "time_end": iso(T0 + 3600)}
    seen = client.get("/vertiports/0/slots", params=q, headers=hdr(auth, "alice"))
    assert seen.status_code == 200, seen.text
    out = seen.json()
    assert out["pads"] == 2 and out["movement_s"] == 75
    assert len(out["slots"]) == 2 and {s["movement"] for s in out["slots"]} == {"departure"}
    assert [s["operation_id"] for s in out["slots"]].count(ids["alice"]) == 1
    assert [s["operation_id"] for s in out["slots"]].count(None) == 1  # bob's: an anonymous busy interval
    landing = client.get("/vertiports/2/slots", params=q, headers=hdr(auth, "bob")).json()["slots"]
    assert [s["movement"] for s in landing] == ["arrival", "arrival"]
    a, b = landing
    assert a["pad"] == b["pad"] == 1 and a["time_end"] <= b["time_start"]  # one pad: landings apart

    problem(client.get("/vertiports/nope/slots", params=q, headers=hdr(auth, "alice")), 404)
    bad = {"time_start": iso(T0), "time_end": iso(T0 - 1)}
    problem(client.get("/vertiports/0/slots", params=bad, headers=hdr(auth, "alice")), 422)
    naive = {"time_start": iso(T0 + 60).removesuffix("Z"), "time_end": iso(T0)}
    problem(client.get("/vertiports/0/slots", params=naive, headers=hdr(auth, "alice")), 422)
    problem(client.get("/vertiports/0/slots", headers=hdr(auth, "alice")), 422)
