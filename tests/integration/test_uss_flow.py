"""Two USSs without a DSS: real API and worker processes, separate databases, real dev-key tokens.

USS A and USS B each run ``python -m app serve`` on their own PostGIS database; A also runs a worker
(BlueSky contract fitting and the notification outbox). Each subscribes to the other. An intent accepted
at A is published in F3548 shape, notified to B through A's outbox, and becomes an obstacle for B's
planner; its cancellation is notified too, and reaches B even though B was down when it happened.
"""

from __future__ import annotations

import math
import time
import uuid
from pathlib import Path

import httpx
import psycopg
import pytest
from implicitdict import ImplicitDict
from uas_standards.astm.f3548.v21 import api as f3548

from app.api.auth import SCOPE_STRATEGIC_COORDINATION, AuthSettings, mint_dev_token
from app.domain.volume4d import Volume4D, f3548_time
from tests.conftest import Processes, create_database, drop_database, free_port, reset_database

pytestmark = [pytest.mark.db, pytest.mark.bluesky]

HOUR = 3600.0
T0 = math.floor(time.time() / HOUR) * HOUR + 2 * 86400.0  # inside the 30-day plan horizon
FAST_MC = {"aircraft": 20, "seed": 1}


def iso(t: float) -> str:
    return f3548_time(t)["value"]


@pytest.fixture
def second_db(dc_doc):
    """USS B's own database, migrated, with the DC airspace; dropped afterwards."""
    name = f"uam_test_b_{uuid.uuid4().hex[:8]}"
    url = create_database(name)
    try:
        reset_database(url, dc_doc)
        yield url
    finally:
        drop_database(name)


def whole_airspace(t0: float, t1: float) -> dict:
    return Volume4D(
        outline=((-77.14, 38.80), (-76.94, 38.80), (-76.94, 38.95), (-77.14, 38.95)),
        altitude_lower=0.0,
        altitude_upper=1000.0,
        time_start=t0,
        time_end=t1,
    ).to_f3548()


def wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.5)
    raise AssertionError(f"timed out waiting for {what}")


def foreign_row(url: str, intent_id: str):
    with psycopg.connect(url) as conn:
        return conn.execute(
            "SELECT ovn, version, state, deleted_at, manager FROM foreign_intents WHERE id = %s", (intent_id,)
        ).fetchone()


def test_two_uss_share_one_airspace_without_a_dss(fresh_db, second_db, tmp_path: Path):
    keys = tmp_path / "keys"
    auth = AuthSettings(mode="dev", dev_key_dir=keys)
    port_a, port_b = free_port(), free_port()
    base_a, base_b = f"http://127.0.0.1:{port_a}", f"http://127.0.0.1:{port_b}"
    common = {"AUTH_MODE": "dev", "AUTH_DEV_KEY_DIR": str(keys), "USS_NOTIFY_BASE_DELAY_S": "0.2"}
    env_a = {**common, "USS_BASE_URL": base_a, "USS_MANAGER": "uss-a"}
    env_b = {**common, "USS_BASE_URL": base_b, "USS_MANAGER": "uss-b"}
    uss_a = {"Authorization": f"Bearer {mint_dev_token(auth, 'uss-a', [SCOPE_STRATEGIC_COORDINATION])}"}
    uss_b = {"Authorization": f"Bearer {mint_dev_token(auth, 'uss-b', [SCOPE_STRATEGIC_COORDINATION])}"}
    alice = {"Authorization": f"Bearer {mint_dev_token(auth, 'alice')}"}
    bob = {"Authorization": f"Bearer {mint_dev_token(auth, 'bob')}"}

    a, b = Processes(fresh_db, tmp_path), Processes(second_db, tmp_path)
    try:
        a.api(port=port_a, **env_a)
        a.worker(**env_a)
        b.api(port=port_b, **env_b)
        api_b = b.procs[-1]

        # each USS subscribes to the other for the whole airspace over the next hours
        for base, hdr, peer in ((base_a, uss_b, base_b), (base_b, uss_a, base_a)):
            body = {"extents": whole_airspace(T0 - HOUR, T0 + 6 * HOUR), "uss_base_url": peer}
            r = httpx.put(f"{base}/subscriptions/{uuid.uuid4()}", json=body, headers=hdr, timeout=30)
            assert r.status_code == 200, r.text
            ImplicitDict.parse(r.json(), f3548.PutSubscriptionResponse)

        trip = {
            "origin": "0",
            "destination": "2",
            "earliest_departure": iso(T0),
            "latest_departure": iso(T0 + 300),
            "cruise_speed_mps": 15,
            "monte_carlo": FAST_MC,
        }
        r = httpx.post(
            f"{base_a}/operations",
            params={"wait": "true", "timeout": 240},
            json=trip,
            headers=alice,
            timeout=300,
        )
        assert r.status_code == 201, r.text
        op = r.json()
        assert op["state"] == "Accepted", op

        # A publishes it in F3548 shape (to USSs only)
        r = httpx.get(f"{base_a}/uss/v1/operational_intents/{op['id']}", headers=uss_b, timeout=30)
        assert r.status_code == 200, r.text
        details = ImplicitDict.parse(r.json(), f3548.GetOperationalIntentDetailsResponse).operational_intent
        assert details.reference.id == op["id"] and details.reference.ovn == op["ovn"]
        assert details.reference.state == "Accepted" and details.reference.manager == "uss-a"
        assert details.reference.uss_base_url == base_a
        contract = httpx.get(f"{base_a}/operations/{op['id']}/contract", headers=alice, timeout=30).json()
        assert len(details.details.volumes) == len(contract["features"]) > 0
        assert httpx.get(f"{base_a}/uss/v1/operational_intents/{op['id']}", headers=alice).status_code == 403
        q = {"area_of_interest": whole_airspace(T0 - HOUR, T0 + 6 * HOUR)}
        r = httpx.post(
            f"{base_a}/dss/v1/operational_intent_references/query", json=q, headers=uss_b, timeout=30
        )
        refs = ImplicitDict.parse(r.json(), f3548.QueryOperationalIntentReferenceResponse)
        assert [x.id for x in refs.operational_intent_references] == [op["id"]]

        # A's worker notified B through the outbox: B stores it as a foreign intent
        row = wait_for(lambda: foreign_row(second_db, op["id"]), 60, "the notification at B")
        assert row[0] == op["ovn"] and row[2] == "Accepted" and row[3] is None and row[4] == "uss-a"

        # ...and B's planner avoids it: the same trip planned at B gets another route or departure
        r = httpx.post(f"{base_b}/operations", json=trip, headers=bob, timeout=60)
        assert r.status_code == 202, r.text
        at_b = r.json()
        assert (at_b["departure"], at_b["route"]["coordinates"]) != (
            op["departure"],
            op["route"]["coordinates"],
        )
        assert httpx.delete(f"{base_b}/operations/{at_b['id']}", headers=bob, timeout=30).status_code == 200

        # the F3548 lifecycle at A: each step changes the OVN, a stale OVN is refused, B is notified
        step = f"{base_a}/operations/{op['id']}/f3548_state"
        r = httpx.put(step, json={"state": "Activated", "ovn": "stale"}, headers=alice, timeout=30)
        assert r.status_code == 409, r.text
        assert httpx.put(step, json={"state": "Activated", "ovn": op["ovn"]}, headers=bob).status_code == 403
        for state in ("Activated", "Nonconforming"):
            r = httpx.put(step, json={"state": state, "ovn": op["ovn"]}, headers=alice, timeout=30)
            assert r.status_code == 200 and r.json()["f3548_state"] == state, r.text
            assert r.json()["ovn"] != op["ovn"]
            op["ovn"] = r.json()["ovn"]
            row = wait_for(
                lambda s=state: (lambda x: x if x is not None and x[2] == s else None)(
                    foreign_row(second_db, op["id"])
                ),
                60,
                f"{state} at B",
            )
            assert row[0] == op["ovn"]
        r = httpx.get(f"{base_a}/uss/v1/operational_intents/{op['id']}", headers=uss_b, timeout=30)
        oi = ImplicitDict.parse(r.json(), f3548.GetOperationalIntentDetailsResponse).operational_intent
        assert oi.reference.state == "Nonconforming" and oi.details.off_nominal_volumes
        r = httpx.put(step, json={"state": "Accepted", "ovn": op["ovn"]}, headers=alice, timeout=30)
        assert r.status_code == 422, r.text  # not a lifecycle step (an intent ends by DELETE)

        # B goes down; A's operation is cancelled meanwhile; the deletion reaches B once it is back
        api_b.terminate()
        api_b.wait(timeout=30)
        r = httpx.delete(
            f"{base_a}/operations/{op['id']}", params={"ovn": op["ovn"]}, headers=alice, timeout=30
        )
        assert r.status_code == 200 and r.json()["state"] == "Cancelled"
        time.sleep(2.0)  # A retries against a dead peer (with backoff)
        b.api(port=port_b, **env_b)
        row = wait_for(
            lambda: (lambda r: r if r is not None and r[3] is not None else None)(
                foreign_row(second_db, op["id"])
            ),
            90,
            "the deletion at B",
        )
        assert row[3] is not None
        # with A's intent gone, B plans the trip exactly as A did in the empty airspace
        r = httpx.post(f"{base_b}/operations", json=trip, headers=bob, timeout=60)
        assert (r.json()["departure"], r.json()["route"]["coordinates"]) == (
            op["departure"],
            op["route"]["coordinates"],
        )
        with psycopg.connect(fresh_db) as conn:
            delivered, failed, attempts = conn.execute(
                "SELECT count(*) FILTER (WHERE delivered_at IS NOT NULL),"
                " count(*) FILTER (WHERE failed_at IS NOT NULL), max(attempts) FROM uss_outbox"
            ).fetchone()
        assert delivered == 4 and failed == 0 and attempts >= 2  # the deletion needed retries
    finally:
        b.stop()
        a.stop()
