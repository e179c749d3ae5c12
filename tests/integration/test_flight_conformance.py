"""An operation in flight, end to end: real PostGIS, a real API and worker, a real BlueSky flight.

The worker fits the contract (BlueSky Monte-Carlo), a loopback peer USS subscribes to the airspace, and
the flying client (app.cli.fly, BlueSky live flight, telemetry over HTTP, 8x scaled time) activates the
operation, flies it nominally, steers it 150 m off its route for 25 s and back, and ends it on arrival.
Checked along the way: Activated -> Nonconforming (with an off-nominal volume in the F3548 GET,
around the reported position) -> Activated -> Ended, the peer notified of the Nonconforming intent,
the operator's events in order, and no false alarm before the deviation.
"""

from __future__ import annotations

import json
import math
import threading
import time
import uuid
from argparse import Namespace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import httpx
import pytest
from shapely.geometry import Point, Polygon

from app.domain.volume4d import Volume4D, f3548_time

pytestmark = [pytest.mark.db, pytest.mark.bluesky]

FAST_MC = {"aircraft": 40, "seed": 3, "initial_radius_m": 10}


class Peer:
    """A loopback USS recording the (intent id, state) of every F3548 notification."""

    def __init__(self) -> None:
        self.received: list[tuple[str, str | None]] = []
        peer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 (http.server API)
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])) or b"{}")
                ref = (body.get("operational_intent") or {}).get("reference") or {}
                peer.received.append((body.get("operational_intent_id"), ref.get("state")))
                self.send_response(204)
                self.send_header("Content-Length", "0")
                self.end_headers()

            def log_message(self, *args: object) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"


def wait_for(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def test_activate_fly_deviate_nonconforming_back_and_end(processes):
    peer = Peer()
    env = {
        "AUTH_MODE": "none",
        "USS_NOTIFY_BASE_DELAY_S": "0.2",
        "CONFORMANCE_MAX_FUTURE_S": "86400",
        "CONFORMANCE_ACTIVATE_BEFORE_S": "86400",
        "CONFORMANCE_MAX_GAP_S": "120",
    }
    base = processes.api(**env)
    processes.worker(**env)
    client = httpx.Client(base_url=base, timeout=60)
    now = time.time()
    area = Volume4D(
        outline=((-77.14, 38.80), (-76.94, 38.80), (-76.94, 38.95), (-77.14, 38.95)),
        altitude_lower=0.0,
        altitude_upper=1000.0,
        time_start=now,
        time_end=now + 6 * 3600,
    ).to_f3548()
    r = client.put(f"/subscriptions/{uuid.uuid4()}", json={"extents": area, "uss_base_url": peer.url})
    assert r.status_code == 200, r.text
    dep = math.floor(now + 600)
    trip = {
        "origin": "4",
        "destination": "5",
        "earliest_departure": f3548_time(dep)["value"],
        "latest_departure": f3548_time(dep + 120)["value"],
        "cruise_speed_mps": 15,
        "monte_carlo": FAST_MC,
    }
    r = client.post("/operations", params={"wait": "true", "timeout": 300}, json=trip, timeout=320)
    assert r.status_code == 201, r.text
    op = r.json()
    assert op["state"] == "Accepted", op
    assert op["flight_model"]["schedule_keeping"] is True

    from app.cli.fly import Client, fly

    args = Namespace(
        deviate=1,
        by=150.0,
        speed_fault=None,
        deviate_at=60.0,
        deviate_for=25.0,
        activate_lead_s=10.0,
        speedup=8.0,
        batch_s=2,
        threads=2,
        seed=0,
        no_end=False,
        quiet=True,
    )
    seen: dict[str, dict] = {}

    def watch() -> None:  # the F3548 view of the intent while it is off-nominal, as a peer sees it
        while "summary" not in seen:
            d = client.get(f"/uss/v1/operational_intents/{op['id']}")
            if (
                d.status_code == 200
                and d.json()["operational_intent"]["reference"]["state"] == "Nonconforming"
            ):
                seen.setdefault("nonconforming", d.json()["operational_intent"])
                t = client.get(f"/uss/v1/operational_intents/{op['id']}/telemetry")
                if t.status_code == 200:
                    seen.setdefault("telemetry", t.json())
            time.sleep(0.1)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    summary = fly(Client(base, None, 2), [op], args)
    seen["summary"] = summary.to_dict()
    watcher.join(timeout=10)
    s = seen["summary"]
    assert s["errors"] == [] and s["false_alarms"] == 0, s
    assert s["detected"] == 1 and s["ended"] == 1, s

    oi = seen["nonconforming"]
    assert oi["details"]["volumes"] and len(oi["details"]["off_nominal_volumes"]) == 1
    pos = seen["telemetry"]["telemetry"]["position"]
    ring = oi["details"]["off_nominal_volumes"][0]["volume"]["outline_polygon"]["vertices"]
    assert Polygon([(v["lng"], v["lat"]) for v in ring]).contains(Point(pos["longitude"], pos["latitude"]))

    final = client.get(f"/operations/{op['id']}").json()
    assert final["state"] == "Ended"
    events = client.get(f"/operations/{op['id']}/events").json()["events"]
    states = [e["payload"]["to"] for e in events if e["kind"] == "state"]
    assert states[0] == "Activated" and states[-1] == "Ended"
    assert states[:3] == ["Activated", "Nonconforming", "Activated"], states
    stored = client.get(f"/operations/{op['id']}/telemetry", params={"limit": 10000}).json()["reports"]
    assert len(stored) == s["reports_posted"] and any(not x["conforming"] for x in stored)

    # the peer was told of the Nonconforming intent (and of the rest), through the worker's outbox
    wait_for(lambda: (op["id"], "Nonconforming") in peer.received, 60, "the Nonconforming notification")
    wait_for(lambda: (op["id"], None) in peer.received, 60, "the deletion notification after the end")
    peer.server.shutdown()
