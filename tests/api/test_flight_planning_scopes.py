"""Scopes of ``DELETE /flight_planning/v1/flight_plans/{id}`` through the real app on the real PostGIS.

The 0.7.0 YAML declares ``interuss.flight_planning.direct_automated_test``; InterUSS's own client
(``V1FlightPlannerClient.try_end_flight``) sends ``interuss.flight_planning.plan`` and their reference USS
accepts it. Either scope closes the flight; a token with neither is 403 and leaves the flight as it was.
"""

from __future__ import annotations

import json
import time
import uuid

import pytest
from fastapi.testclient import TestClient

from app.api.auth import (
    SCOPE_FLIGHT_PLANNING_PLAN,
    SCOPE_FLIGHT_PLANNING_TEST,
    SCOPE_OPERATIONS_WRITE,
    SCOPE_STRATEGIC_COORDINATION,
    AuthSettings,
    mint_dev_token,
)
from tests.integration.flight_planning_driver import flight_plan, fp_volume

pytestmark = [pytest.mark.db]
HOUR = 3600.0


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


def hdr(auth: AuthSettings, *scopes: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {mint_dev_token(auth, 'uss_qualifier', scopes)}"}


def plan(client: TestClient, auth: AuthSettings, east_m: float) -> str:
    """A Planned flight (an hour from a minute from now), 100 m wide, ``east_m`` metres east; its id."""
    t0 = time.time() + 60
    body = {
        "flight_plan": json.loads(json.dumps(flight_plan([fp_volume(east_m, east_m + 100, t0, t0 + HOUR)]))),
        "execution_style": "IfAllowed",
        "request_id": str(uuid.uuid4()),
    }
    plan_id = str(uuid.uuid4())
    headers = hdr(auth, SCOPE_FLIGHT_PLANNING_PLAN)
    r = client.put(f"/flight_planning/v1/flight_plans/{plan_id}", json=body, headers=headers)
    assert r.status_code == 200 and r.json()["planning_result"] == "Completed", r.text
    return plan_id


def delete(client: TestClient, plan_id: str, headers: dict[str, str]):
    return client.delete(f"/flight_planning/v1/flight_plans/{plan_id}", headers=headers)


@pytest.mark.parametrize("scope", [SCOPE_FLIGHT_PLANNING_PLAN, SCOPE_FLIGHT_PLANNING_TEST])
def test_delete_accepts_either_flight_planning_scope(dev, scope):
    client, auth = dev
    plan_id = plan(client, auth, 0.0)
    r = delete(client, plan_id, hdr(auth, scope))
    assert r.status_code == 200, r.text
    assert r.json()["planning_result"] == "Completed" and r.json()["flight_plan_status"] == "Closed"
    assert delete(client, str(uuid.uuid4()), hdr(auth, scope)).status_code == 404  # unknown: 404


def test_delete_without_either_scope_is_403_and_keeps_the_flight(dev):
    client, auth = dev
    plan_id = plan(client, auth, 0.0)
    for scopes in ((SCOPE_STRATEGIC_COORDINATION, SCOPE_OPERATIONS_WRITE), ("interuss.flight_planning",)):
        r = delete(client, plan_id, hdr(auth, *scopes))
        assert r.status_code == 403, r.text
        assert r.headers["content-type"].startswith("application/problem+json")
        detail = r.json()["detail"]
        assert SCOPE_FLIGHT_PLANNING_PLAN in detail and SCOPE_FLIGHT_PLANNING_TEST in detail, detail
    # the flight is still there: the same space is taken (a second plan over it is Rejected)...
    t0 = time.time() + 60
    body = {
        "flight_plan": json.loads(json.dumps(flight_plan([fp_volume(50, 150, t0, t0 + HOUR)]))),
        "execution_style": "IfAllowed",
        "request_id": str(uuid.uuid4()),
    }
    r = client.put(
        f"/flight_planning/v1/flight_plans/{uuid.uuid4()}",
        json=body,
        headers=hdr(auth, SCOPE_FLIGHT_PLANNING_PLAN),
    )
    assert r.status_code == 200 and r.json()["planning_result"] == "Rejected", r.text
    # ...until a token with a right scope closes it
    r = delete(client, plan_id, hdr(auth, SCOPE_FLIGHT_PLANNING_PLAN))
    assert r.status_code == 200 and r.json()["flight_plan_status"] == "Closed", r.text
