"""End to end: the /map page in headless Chromium against a real API, a real worker and PostGIS.

Two operations are accepted through the API (BlueSky contracts by the worker) and a constraint is added;
the page is loaded in Debian's ``chromium`` through ``chromium-driver`` (selenium), the time slider is
moved with the mouse and the keyboard, and the volumes drawn at the slider's time must be exactly the
stored volumes whose time range holds that time.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from datetime import UTC, datetime

import httpx
import pytest

from tests.conftest import REPO
from tests.timeutil import at, iso

pytestmark = [pytest.mark.db, pytest.mark.bluesky]

T0 = at(hours=24)  # a day ahead, on a whole minute
T = iso(T0)
T5 = iso(T0 + 300)
PAIRS = [("0", "2"), ("6", "4")]
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


def _ts(s: str) -> float:
    return datetime.fromisoformat(s.replace("Z", "+00:00")).astimezone(UTC).timestamp()


def _dev_token(env: dict[str, str]) -> str:
    """A development token minted by the CLI (the last line it prints) with every scope the page needs."""
    scopes = ["uam.operations.write", "uam.operations.read", "uam.airspace.write"]
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "app",
            "token",
            "--subject",
            "e2e-map",
            *[a for s in scopes for a in ("--scope", s)],
        ],
        cwd=REPO,
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.strip().splitlines()[-1]


@pytest.fixture
def service(processes, monkeypatch, tmp_path):
    """API with mandatory tokens (dev key), a worker, two accepted operations and a constraint."""
    auth = {"AUTH_MODE": "dev", "AUTH_DEV_KEY_DIR": str(tmp_path / "keys")}
    for k, v in auth.items():
        monkeypatch.setenv(k, v)
    base = processes.api()
    processes.worker()
    token = _dev_token(auth)
    assert httpx.get(f"{base}/operations").status_code == 401  # the API needs the token, the page does not
    with httpx.Client(base_url=base, timeout=180, headers={"Authorization": f"Bearer {token}"}) as http:
        ops = []
        for origin, dest in PAIRS:
            body = {
                "origin": origin,
                "destination": dest,
                "earliest_departure": T,
                "latest_departure": T5,
                "cruise_speed_mps": 15,
                "monte_carlo": {"aircraft": 40, "seed": 7},
            }
            r = http.post("/operations", params={"wait": "true", "timeout": 170}, json=body)
            assert r.status_code in (201, 202), r.text
            ops.append(r.json())
        assert [o["state"] for o in ops] == ["Accepted", "Accepted"], [o.get("rejection_reason") for o in ops]
        r = http.post(
            "/constraints",
            json={
                "name": "e2e TFR",
                "geometry": {
                    "type": "Polygon",
                    "coordinates": [
                        [
                            [-77.005, 38.835],
                            [-76.995, 38.835],
                            [-76.995, 38.845],
                            [-77.005, 38.845],
                            [-77.005, 38.835],
                        ]
                    ],
                },
                "time_start": T,
                "time_end": iso(T0 + 1800),
            },
        )
        assert r.status_code == 201, r.text
        vols = http.get("/volumes", params={"bbox": "-180,-90,180,90", "limit": 10000}).json()["features"]
        yield base, token, ops, vols


@pytest.fixture
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--disable-background-networking",
        "--window-size=1400,900",
    ):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()


def _expected(vols: list[dict], t: float) -> set[tuple[str, int]]:
    return {
        (f["properties"]["operation_id"], int(f["properties"]["ordinal"]))
        for f in vols
        if _ts(f["properties"]["time_start"]) <= t < _ts(f["properties"]["time_end"])
    }


def _drawn(driver) -> set[tuple[str, int]]:
    from selenium.webdriver.common.by import By

    out = set()
    for node in driver.find_elements(By.CSS_SELECTOR, "#layer-ovs path.ov"):
        if node.get_attribute("data-visible") == "true":
            assert node.value_of_css_property("display") != "none"
            out.add((node.get_attribute("data-op"), int(node.get_attribute("data-ordinal"))))
        else:
            assert node.value_of_css_property("display") == "none"
    return out


def test_map_draws_the_volumes_of_the_slider_time(service, browser, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    base, token, ops, vols = service
    contract_vols = [f for f in vols if f["properties"]["kind"] == "contract"]
    assert {f["properties"]["operation_id"] for f in contract_vols} == {o["id"] for o in ops}

    assert httpx.get(f"{base}/map").status_code == 200
    browser.get(f"{base}/map#token={token}")
    WebDriverWait(browser, 30).until(
        ec.text_to_be_present_in_element_attribute((By.ID, "status"), "data-state", "ready")
    )
    css = browser.find_elements
    assert len(css(By.CSS_SELECTOR, "#layer-bounds path.bounds")) == 1
    assert len(css(By.CSS_SELECTOR, "#layer-nfz path.nfz")) == 14
    assert len(css(By.CSS_SELECTOR, "#layer-vertiports g.vertiport")) == 10
    assert len(css(By.CSS_SELECTOR, "#layer-constraints path.constraint")) == 1
    routes = css(By.CSS_SELECTOR, "#layer-routes path.route")
    assert {r.get_attribute("data-op") for r in routes} == {o["id"] for o in ops}
    assert {r.get_attribute("data-state") for r in routes} == {"Accepted"}
    assert len(css(By.CSS_SELECTOR, "#layer-ovs path.ov")) == len(vols)

    svg = browser.find_element(By.ID, "map")
    slider = browser.find_element(By.ID, "slider")
    t_min = float(svg.get_attribute("data-time"))  # the slider starts at the earliest time
    assert _drawn(browser) == _expected(vols, t_min)

    # Drag with the mouse to about a third of the track, then step with the keyboard.
    width = slider.size["width"]
    ActionChains(browser).move_to_element_with_offset(
        slider, int(-width / 2 + width / 3), 0
    ).click().perform()
    t1 = float(svg.get_attribute("data-time"))
    assert t1 > t_min
    seen = _drawn(browser)
    assert seen == _expected(vols, t1) and seen, (t1, seen)
    assert int(svg.get_attribute("data-visible-volumes")) == len(seen)
    slider.send_keys(*([Keys.ARROW_RIGHT] * 45))
    t2 = float(svg.get_attribute("data-time"))
    assert t2 == t1 + 45
    assert _drawn(browser) == _expected(vols, t2)
    browser.save_screenshot(str(tmp_path / "map.png"))

    # A click on a drawn volume shows its operation and fetches its contract.
    node = next(
        n for n in css(By.CSS_SELECTOR, "#layer-ovs path.ov") if n.get_attribute("data-visible") == "true"
    )
    op_id = node.get_attribute("data-op")
    browser.execute_script("arguments[0].dispatchEvent(new MouseEvent('click', {bubbles: true}))", node)
    WebDriverWait(browser, 10).until(ec.text_to_be_present_in_element((By.ID, "contract-info"), "OVs"))
    details = browser.find_element(By.ID, "details").text
    assert op_id in details and "Accepted" in details
    n_ovs = sum(1 for f in contract_vols if f["properties"]["operation_id"] == op_id)
    assert f"contract: {n_ovs} OVs" in browser.find_element(By.ID, "contract-info").text

    # A click on a vertiport shows its pads and the slots booked on them (GET /vertiports/{id}/slots).
    origin = ops[0]["origin"]["vertiport"]
    port = browser.find_element(By.CSS_SELECTOR, f'#layer-vertiports g.vertiport[data-id="{origin}"]')
    browser.execute_script("arguments[0].dispatchEvent(new MouseEvent('click', {bubbles: true}))", port)
    WebDriverWait(browser, 10).until(ec.text_to_be_present_in_element((By.ID, "details"), "pads busy now"))
    assert css(By.CSS_SELECTOR, "#details table.pad-slots tr.pad-slot")
    assert ops[0]["id"][:8] in browser.find_element(By.ID, "details").text  # the caller's own, named
