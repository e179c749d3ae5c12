"""Pads under concurrency: 30 intents from one single-pad vertiport (same 10-minute window, movement_s
60) from 16 concurrent clients through two ``python -m app serve`` processes. Each process keeps its own
pad book, synced by the airspace sequence: every take-off the planners accept is >= 60 s from the next,
at least 9 are accepted, the rest are rejected with a reason naming the vertiport, and the slots read
back from ``GET /vertiports/0/slots`` agree with the operations. No worker: planning decides here."""

from __future__ import annotations

import copy
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from app.api.auth import SCOPE_AIRSPACE_WRITE, AuthSettings, mint_dev_token
from tests.timeutil import at, iso

pytestmark = [pytest.mark.db]

INTENTS = 30
CLIENTS = 16
MOVEMENT_S = 60.0
DESTS = ["1", "2", "3", "4", "5", "6", "7", "8", "9"]


def test_thirty_intents_one_pad_sixteen_clients_two_apis(processes, tmp_path, dc_doc):
    keys = tmp_path / "keys"
    auth = AuthSettings(mode="dev", dev_key_dir=keys)
    env = {"AUTH_MODE": "dev", "AUTH_DEV_KEY_DIR": str(keys)}
    bases = [processes.api(**env), processes.api(**env)]
    admin = {"Authorization": f"Bearer {mint_dev_token(auth, 'admin', [SCOPE_AIRSPACE_WRITE])}"}
    doc = copy.deepcopy(dc_doc)
    for f in doc["features"]:
        p = f["properties"]
        if p["kind"] == "vertiport":
            p["pads"], p["movement_s"] = (1 if str(p["id"]) == "0" else 8), MOVEMENT_S
    r = httpx.put(f"{bases[0]}/airspace", json=doc, headers=admin, timeout=120)
    assert r.status_code == 200, r.text

    t0 = at(hours=4)
    tokens = [mint_dev_token(auth, f"operator-{k}") for k in range(CLIENTS)]

    def submit(i: int) -> dict:
        body = {
            "origin": "0",
            "destination": DESTS[i % len(DESTS)],
            "earliest_departure": iso(t0),
            "latest_departure": iso(t0 + 600),
            "cruise_speed_mps": 15,
        }
        headers = {"Authorization": f"Bearer {tokens[i % CLIENTS]}"}
        r = httpx.post(f"{bases[i % 2]}/operations", json=body, headers=headers, timeout=300)
        assert r.status_code in (201, 202), r.text
        return {**r.json(), "token": tokens[i % CLIENTS]}

    with ThreadPoolExecutor(CLIENTS) as pool:
        ops = list(pool.map(submit, range(INTENTS)))

    planned = [o for o in ops if o["state"] == "Planned"]
    rejected = [o for o in ops if o["state"] == "Rejected"]
    assert len(planned) + len(rejected) == INTENTS
    assert len(planned) >= 9, [o.get("rejection_reason") for o in rejected]
    assert rejected
    for o in rejected:
        assert "vertiport '0'" in (o.get("rejection_reason") or ""), o.get("rejection_reason")
    deps = sorted(httpx_time(o["departure"]) for o in planned)
    assert all(b - a >= MOVEMENT_S - 1e-3 for a, b in zip(deps, deps[1:], strict=False)), deps

    # the slots as others see them (anonymous) and as each owner sees them (named), from the other API
    q = {"time_start": iso(t0 - 60), "time_end": iso(t0 + 3600)}
    seen = httpx.get(f"{bases[1]}/vertiports/0/slots", params=q, headers=admin, timeout=60).json()
    slots = seen["slots"]
    assert len(slots) == len(planned) and {s["pad"] for s in slots} == {1}
    assert all(s["operation_id"] is None for s in slots)  # the admin owns none of them
    spans = sorted((httpx_time(s["time_start"]), httpx_time(s["time_end"])) for s in slots)
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:], strict=False))
    assert [s for s, _ in spans] == deps
    for o in planned[:3]:
        mine = httpx.get(
            f"{bases[0]}/vertiports/0/slots", params=q, headers={"Authorization": f"Bearer {o['token']}"}
        ).json()["slots"]
        assert o["id"] in {s["operation_id"] for s in mine}


def httpx_time(s: str) -> float:
    from app.domain.airspace import parse_time

    return parse_time(s)
