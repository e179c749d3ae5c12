"""The contract flow with real processes: uvicorn APIs and procrastinate workers running BlueSky.

These start real ``python -m app serve`` / ``python -m app worker`` processes on the test database.
Monte-Carlo fleets are kept small (20-40 aircraft) so the suite stays within a few minutes.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from app.verification.pairwise import find_conflicts
from tests.timeutil import at, iso, iso_ms

pytestmark = [pytest.mark.db, pytest.mark.bluesky]

T0 = at(hours=24)  # a day ahead, on a whole minute
T = iso(T0)
FAST_MC = {"aircraft": 20, "seed": 1}


def intent(origin: str, dest: str, latest: str = iso(T0 + 300), **kw) -> dict:
    return {
        "origin": origin,
        "destination": dest,
        "earliest_departure": T,
        "latest_departure": latest,
        "cruise_speed_mps": 15,
        "monte_carlo": FAST_MC,
        **kw,
    }


def submit_wait(base: str, body: dict, timeout: float = 240) -> dict:
    r = httpx.post(
        f"{base}/operations", params={"wait": "true", "timeout": timeout}, json=body, timeout=timeout + 30
    )
    assert r.status_code in (201, 202), r.text
    return r.json()


def volume4d(feature: dict) -> dict:
    """A published contract feature as an F3548 Volume4D dict (for the independent checker)."""
    p = feature["properties"]
    ring = feature["geometry"]["coordinates"][0][:-1]
    return {
        "volume": {
            "outline_polygon": {"vertices": [{"lng": x, "lat": y} for x, y in ring]},
            "altitude_lower": {"value": p["altitude_lower_m"], "reference": "W84", "units": "M"},
            "altitude_upper": {"value": p["altitude_upper_m"], "reference": "W84", "units": "M"},
        },
        "time_start": {"value": p["time_start"], "format": "RFC3339"},
        "time_end": {"value": p["time_end"], "format": "RFC3339"},
    }


def test_submit_accept_and_query_contract_by_4d_area_then_cancel_frees_space(processes):
    base = processes.api()
    processes.worker()
    # The exact request of the issue (plus a small fleet), answered once decided.
    a = submit_wait(base, intent("0", "2", latest=T))
    assert a["state"] == "Accepted", a
    assert a["route"]["type"] == "LineString" and a["departure"] == iso_ms(T0)
    assert a["contract"] == f"/operations/{a['id']}/contract"
    contract = httpx.get(base + a["contract"]).json()
    assert contract["type"] == "FeatureCollection" and len(contract["features"]) >= 3
    ov = contract["features"][len(contract["features"]) // 2]
    xs = [c[0] for c in ov["geometry"]["coordinates"][0]]
    ys = [c[1] for c in ov["geometry"]["coordinates"][0]]
    p = ov["properties"]
    q = {
        "bbox": f"{min(xs)},{min(ys)},{max(xs)},{max(ys)}",
        "time_start": p["time_start"],
        "time_end": p["time_end"],
        "altitude_lower_m": p["altitude_lower_m"],
        "altitude_upper_m": p["altitude_upper_m"],
    }
    found = httpx.get(f"{base}/volumes", params=q).json()["features"]
    assert {(f["properties"]["operation_id"], f["properties"]["kind"]) for f in found} == {
        (a["id"], "contract")
    }
    assert (
        httpx.get(f"{base}/volumes", params={**q, "altitude_lower_m": 500, "altitude_upper_m": 600}).json()[
            "features"
        ]
        == []
    )
    assert httpx.get(f"{base}/jobs/{a['job']['id']}").json()["state"] == "succeeded"
    ready = httpx.get(f"{base}/readyz")
    assert ready.status_code == 200 and ready.json()["checks"]["workers"] >= 1

    # A second identical intent with no departure freedom cannot have the short route at T.
    b = submit_wait(base, intent("0", "2", latest=T))
    short = a["route"]["coordinates"]
    assert b["state"] == "Rejected" or b["route"]["coordinates"] != short
    if b["state"] == "Rejected":
        assert b["rejection_reason"]
    # Cancel the first: the space is free and the same intent now gets the short route.
    assert httpx.delete(f"{base}/operations/{a['id']}").json()["state"] == "Cancelled"
    assert httpx.get(base + a["contract"]).status_code == 404
    if b["state"] in ("Planned", "Accepted"):
        httpx.delete(f"{base}/operations/{b['id']}")
    c = submit_wait(base, intent("0", "2", latest=T))
    assert c["state"] == "Accepted", c
    assert c["route"]["coordinates"] == short and c["departure"] == a["departure"]


def test_two_apis_and_two_workers_accept_only_non_conflicting_contracts(processes):
    apis = [processes.api(), processes.api()]
    processes.worker()
    processes.worker()
    pairs = [("0", "2"), ("2", "0"), ("1", "3"), ("3", "1"), ("0", "3"), ("3", "0"), ("1", "2"), ("2", "1")]
    bodies = [intent(o, d, latest=iso(T0 + 120)) for o, d in pairs]
    with ThreadPoolExecutor(len(bodies)) as pool:
        ops = list(pool.map(lambda ib: submit_wait(apis[ib[0] % 2], ib[1]), enumerate(bodies)))
    states = [o["state"] for o in ops]
    assert all(s in ("Accepted", "Rejected") for s in states), states
    assert all(o["rejection_reason"] for o in ops if o["state"] == "Rejected")
    accepted = [o for o in ops if o["state"] == "Accepted"]
    assert len(accepted) >= 2, states
    published = {
        o["id"]: [volume4d(f) for f in httpx.get(apis[0] + o["contract"]).json()["features"]]
        for o in accepted
    }
    assert find_conflicts(published) == []


def test_a_worker_killed_mid_job_leaves_nothing_stuck(processes):
    base = processes.api()
    first = processes.worker()
    r = httpx.post(
        f"{base}/operations", json=intent("0", "2", monte_carlo={"aircraft": 40, "seed": 2}), timeout=60
    )
    assert r.status_code == 202, r.text
    op = r.json()
    job = op["job"]["href"]
    deadline = time.monotonic() + 180
    while httpx.get(base + job).json()["stage"] != "simulating":
        assert time.monotonic() < deadline, "the worker never started the job"
        time.sleep(0.05)
    first.kill()
    first.wait()
    assert httpx.get(f"{base}/operations/{op['id']}").json()["state"] == "Planned"
    processes.worker(WORKER_STALLED_AFTER_S="3")
    deadline = time.monotonic() + 240
    while (now := httpx.get(f"{base}/operations/{op['id']}").json())["state"] == "Planned":
        assert time.monotonic() < deadline, "operation stuck in Planned after its worker died"
        time.sleep(0.5)
    status = httpx.get(base + job).json()
    if now["state"] == "Accepted":
        assert status["attempts"] >= 2, status  # the stalled job was retried by the surviving worker
    else:
        assert now["state"] == "Rejected" and now["rejection_reason"], now
