"""Operator events across API replicas: two real API processes on one PostGIS database.

An operator listens on replica A's ``GET /events`` (server-sent events); its operation is activated and
driven off-nominal through replica B. The events reach A's open stream (LISTEN/NOTIFY), in order, and a
reconnect with ``Last-Event-ID`` resumes after the last one seen.
"""

from __future__ import annotations

import json
import math
import threading
import time
import uuid

import httpx
import numpy as np
import pytest

from tests.conftest import make_settings
from tests.scripted_sim import ScriptedSimulator
from tests.timeutil import iso

pytestmark = [pytest.mark.db]


def parse(value: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(value.replace("Z", "+00:00")).timestamp()


def test_events_reach_the_stream_of_another_replica_and_resume(processes, fresh_db):
    from app.bootstrap import build
    from app.services.operations.contract_job import generate_contract

    # streams re-read the table only every 10 minutes: within this test only a NOTIFY can deliver
    env = {"AUTH_MODE": "none", "CONFORMANCE_MAX_FUTURE_S": "3600", "CONFORMANCE_EVENTS_RECHECK_S": "600"}
    a, b = processes.api(**env), processes.api(**env)
    dep = math.floor(time.time() + 120)
    trip = {
        "origin": "0",
        "destination": "2",
        "earliest_departure": iso(dep),
        "latest_departure": iso(dep + 60),
        "cruise_speed_mps": 15,
    }
    r = httpx.post(f"{b}/operations", json=trip, timeout=60)
    assert r.status_code == 202, r.text
    op_id = r.json()["id"]
    c = build(make_settings(fresh_db))
    try:
        generate_contract(c.ctx, ScriptedSimulator(), uuid.UUID(op_id))
    finally:
        c.close()

    seen: list[dict] = []
    ready = threading.Event()

    def listen() -> None:
        with httpx.stream("GET", f"{a}/events", timeout=httpx.Timeout(60, read=60)) as s:
            ready.set()
            for line in s.iter_lines():
                if line.startswith("data:"):
                    seen.append(json.loads(line[5:]))
                    if len(seen) >= 3:
                        return

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    assert ready.wait(30)
    time.sleep(1.0)  # the stream is open on A before anything happens on B
    op = httpx.get(f"{b}/operations/{op_id}").json()
    live = httpx.post(f"{b}/operations/{op_id}/activate", params={"ovn": op["ovn"]}, timeout=30).json()
    assert live["state"] == "Activated", live
    etas = np.array([parse(e["eta"]) for e in op["etas"]])
    t = parse(op["departure"]) + 5
    report = {
        "time": iso(t),
        "lon": float(np.interp(t, etas, [e["lon"] for e in op["etas"]])),
        "lat": float(np.interp(t, etas, [e["lat"] for e in op["etas"]])) + 200 / 111_320.0,
        "altitude_m": (op["altitude_lower_m"] + op["altitude_upper_m"]) / 2,
    }
    r = httpx.post(f"{b}/operations/{op_id}/telemetry", json={"reports": [report]}, timeout=30)
    assert r.json()["state"] == "Nonconforming", r.text
    th.join(timeout=30)
    assert [e["kind"] for e in seen][:2] == ["state", "state"], seen
    assert seen[0]["payload"]["to"] == "Activated" and seen[1]["payload"]["to"] == "Nonconforming"
    assert all(e["operation_id"] == op_id for e in seen)
    ids = [e["id"] for e in seen]
    assert ids == sorted(ids)
    # resume on replica B after the first event: the rest, and nothing before it
    with httpx.Client(timeout=30) as client:
        rest = client.get(f"{b}/events", params={"once": "true"}, headers={"Last-Event-ID": str(ids[0])})
    got = [json.loads(x[5:])["id"] for x in rest.text.splitlines() if x.startswith("data:")]
    assert got[: len(ids) - 1] == ids[1:] and ids[0] not in got
