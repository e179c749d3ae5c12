"""``python -m app fly`` with its defaults raises no alarm: 20 nominal DC flights, real PostGIS and BlueSky.

One API and two workers (the service's conformance defaults: CONFORMANCE_MAX_GAP_S 10 s; the janitor
every second) serve all 20. The flying client runs as a user runs it:
``python -m app fly --all --url …``, real time, its default activation lead (20 s before each
departure), so every flight spends 20 wall seconds Activated on its pad, twice the gap, while the
janitor watches. What is cheap here and does not change that proof: the flights are 400-m hops from
20 points spread over the city (about 30 s in the air), all departing within 20 s of each other, with
Monte-Carlo contracts of 40 aircraft (the service's default is 100) fitted by two workers.

Checked from the service's own records: no operation ever left Activated before it ended (its event
history, which holds the janitor's changes too), and each reported on its pad before its departure,
every report conforming.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest
from shapely.geometry import LineString, Point, shape

from app.domain.geo import LocalFrame
from app.domain.volume4d import f3548_time
from tests.conftest import REPO

pytestmark = [pytest.mark.db, pytest.mark.bluesky]

FLIGHTS = 20
HOP_M = 400.0
CLEAR_M = 150.0  # origin and hop this far from every NFZ and inside the bounds by as much


def hops(dc_doc: dict, n: int) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """``n`` (origin, destination) lon/lat pairs: 400-m hops on a 1.2-km grid, clear of the NFZs."""
    feats = dc_doc["features"]
    bounds = next(shape(f["geometry"]) for f in feats if f["properties"]["kind"] == "operational_bounds")
    c = bounds.centroid
    frame = LocalFrame(c.x, c.y)
    area = frame.geometry_to_local(bounds).buffer(-CLEAR_M)
    nfz = [frame.geometry_to_local(shape(f["geometry"])) for f in feats if f["properties"]["kind"] == "nfz"]
    x0, y0, x1, y1 = area.bounds
    out = []
    for y in np.arange(y0 + 600.0, y1, 1200.0):
        for x in np.arange(x0 + 600.0, x1, 1200.0):
            for ang in (0.0, 90.0, 180.0, 270.0):
                b = (x + HOP_M * math.cos(math.radians(ang)), y + HOP_M * math.sin(math.radians(ang)))
                hop = LineString([(x, y), b])
                if area.contains(hop) and all(z.distance(hop) > CLEAR_M for z in nfz):
                    out.append((frame.point_to_wgs84(x, y), frame.point_to_wgs84(*b)))
                    break
    assert len(out) >= n, f"only {len(out)} clear hops"
    step = len(out) / n  # spread over the city
    return [out[int(k * step)] for k in range(n)]


def test_fly_with_its_defaults_raises_no_alarm_on_20_nominal_flights(processes, dc_doc):
    base = processes.api()
    processes.worker()
    processes.worker()
    client = httpx.Client(base_url=base, timeout=60)
    # 20 contracts take 30-70 s on the shared 2-core machine: they are decided before the first
    # activation, 20 s before the first departure
    dep0 = math.floor(time.time() + 180)
    ids = []
    for k, (o, d) in enumerate(hops(dc_doc, FLIGHTS)):
        r = client.post(
            "/operations",
            json={
                "origin": {"lon": o[0], "lat": o[1]},
                "destination": {"lon": d[0], "lat": d[1]},
                "earliest_departure": f3548_time(dep0 + k)["value"],
                "latest_departure": f3548_time(dep0 + k + 60)["value"],
                "cruise_speed_mps": 15,
                "monte_carlo": {"aircraft": 40},
            },
        )
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    deadline = time.monotonic() + 600
    while True:
        ops = [client.get(f"/operations/{i}").json() for i in ids]
        if all(o["state"] != "Planned" for o in ops) or time.monotonic() > deadline:
            break
        time.sleep(2)
    assert [o["state"] for o in ops] == ["Accepted"] * FLIGHTS, [o.get("rejection_reason") for o in ops]
    first = min(datetime_s(o["departure"]) for o in ops)
    assert time.time() < first - 21, "the contracts took too long: the first flight would start late"

    run = subprocess.run(
        [sys.executable, "-m", "app", "fly", "--all", "--url", base, "--json", "--quiet"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = json.loads(run.stdout)
    assert summary["flights"] == FLIGHTS and summary["ended"] == FLIGHTS, summary
    assert summary["errors"] == [] and summary["rejected_batches"] == 0, summary
    assert summary["false_alarms"] == 0 and summary["nonconforming_events_nominal"] == 0, summary

    for o in ops:  # the service's own record, independent of what the client counted
        events = client.get(f"/operations/{o['id']}/events").json()["events"]
        states = [e["payload"]["to"] for e in events if e["kind"] == "state"]
        assert states == ["Activated", "Ended"], (o["id"], [e["payload"] for e in events])
        reports = client.get(f"/operations/{o['id']}/telemetry", params={"limit": 10000}).json()["reports"]
        dep = datetime_s(o["departure"])
        on_pad = [x for x in reports if datetime_s(x["time"]) < dep]
        assert len(on_pad) >= 15, len(on_pad)  # it reported from its activation on, once a second
        assert all(x["conforming"] for x in reports)
        origin = o["route"]["coordinates"][0]
        assert all(
            Point(x["lon"], x["lat"]).distance(Point(origin[0], origin[1])) < 40.0 / 85_000.0 for x in on_pad
        )


def datetime_s(value: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(value.replace("Z", "+00:00")).timestamp()
