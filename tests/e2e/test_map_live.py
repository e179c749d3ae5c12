"""End to end: /map's live layer in headless Chromium against a real API and PostGIS.

An operation (contract fitted from the scripted fleet) is activated and reports a position 200 m off
its route through the API; the page must draw it in the live layer, at that position's state
(Nonconforming), and after a conforming report, Activated. With a flight live, the time slider opens
at now (not at the first departure) and follows now until it is moved; the "now" button follows again.
"""

from __future__ import annotations

import math
import time
import uuid
from datetime import datetime

import httpx
import numpy as np
import pytest

from tests.conftest import make_settings
from tests.e2e.test_map import browser  # noqa: F401 (the headless Chromium fixture)
from tests.scripted_sim import ScriptedSimulator
from tests.timeutil import iso

pytestmark = [pytest.mark.db]


def _t(s: str) -> float:
    return datetime.fromisoformat(s.replace("Z", "+00:00")).timestamp()


def _report(op: dict, t: float, north_m: float) -> dict:
    etas = np.array([_t(e["eta"]) for e in op["etas"]])
    return {
        "time": iso(t),
        "lon": float(np.interp(t, etas, [e["lon"] for e in op["etas"]])),
        "lat": float(np.interp(t, etas, [e["lat"] for e in op["etas"]])) + north_m / 111_320.0,
        "altitude_m": (op["altitude_lower_m"] + op["altitude_upper_m"]) / 2,
    }


def test_the_map_shows_live_positions_and_states(processes, fresh_db, browser):  # noqa: F811
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    from app.bootstrap import build
    from app.services.operations.contract_job import generate_contract

    base = processes.api(AUTH_MODE="none", CONFORMANCE_MAX_FUTURE_S="3600")
    dep = math.floor(time.time() + 120)
    trip = {
        "origin": "0",
        "destination": "2",
        "earliest_departure": iso(dep),
        "latest_departure": iso(dep + 60),
        "cruise_speed_mps": 15,
    }
    op_id = httpx.post(f"{base}/operations", json=trip, timeout=60).json()["id"]
    c = build(make_settings(fresh_db))
    try:
        generate_contract(c.ctx, ScriptedSimulator(), uuid.UUID(op_id))
    finally:
        c.close()
    op = httpx.get(f"{base}/operations/{op_id}").json()
    httpx.post(
        f"{base}/operations/{op_id}/activate", params={"ovn": op["ovn"]}, timeout=30
    ).raise_for_status()
    t0 = _t(op["departure"]) + 5
    r = httpx.post(
        f"{base}/operations/{op_id}/telemetry", json={"reports": [_report(op, t0, 200.0)]}, timeout=30
    )
    assert r.json()["state"] == "Nonconforming", r.text

    browser.get(f"{base}/map")
    sel = f'#layer-live g.live[data-op="{op_id}"]'
    node = WebDriverWait(browser, 30).until(lambda d: d.find_elements(By.CSS_SELECTOR, sel))[0]
    assert node.get_attribute("data-state") == "Nonconforming"
    assert "Nonconforming" in browser.find_element(By.ID, "live-counts").text
    # the drawn position is the reported one (the page's own projection of lon/lat)
    x, y = browser.execute_script("const f = window.uamMap.live[0]; return [f.lon, f.lat];")
    assert abs(y - _report(op, t0, 200.0)["lat"]) < 1e-9 and abs(x - _report(op, t0, 200.0)["lon"]) < 1e-9
    r = httpx.post(
        f"{base}/operations/{op_id}/telemetry", json={"reports": [_report(op, t0 + 1, 0.0)]}, timeout=30
    )
    assert r.json()["state"] == "Activated", r.text
    WebDriverWait(browser, 30).until(
        lambda d: d.find_elements(By.CSS_SELECTOR, f'{sel}[data-state="Activated"]')
    )
    _slider_follows_now(browser)


def _slider_follows_now(driver) -> None:
    """A flight is live: the slider is at now (the driver's clock) and moves with it until moved."""
    from selenium.webdriver.support.ui import WebDriverWait

    def offset(d) -> float:  # the slider's time minus the driver's now, seconds
        return d.execute_script("return +document.getElementById('map').dataset.time - Date.now() / 1000;")

    svg = driver.find_element("id", "map")
    assert svg.get_attribute("data-follow") == "true"
    assert abs(offset(driver)) < 3.0  # at now, not at the departure (about 120 s ahead)
    first = float(svg.get_attribute("data-time"))
    WebDriverWait(driver, 10).until(lambda d: float(svg.get_attribute("data-time")) > first)  # it follows
    later = float(svg.get_attribute("data-time"))
    driver.execute_script(
        "const s = document.getElementById('slider'); s.value = 0; s.dispatchEvent(new Event('input'));"
    )
    moved = float(svg.get_attribute("data-time"))
    assert svg.get_attribute("data-follow") == "false" and moved < later
    time.sleep(1.5)  # a follow tick has passed: the moved slider stays where the user put it
    assert float(svg.get_attribute("data-time")) == moved
    driver.find_element("id", "now").click()
    assert svg.get_attribute("data-follow") == "true" and abs(offset(driver)) < 3.0
