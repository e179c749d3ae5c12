"""The operations files against the real Prometheus (Debian ``prometheus``: promtool and the server).

``promtool`` checks ops/prometheus/; then a real Prometheus, with that scrape config pointed at a real
API and worker (``processes``), scrapes them while an intent is decided, and its HTTP API answers the
plan-duration and contract-job counts. The same run checks the request id's way from the client into
the API's and the worker's JSON log lines, and that ``/metrics`` names no operation, owner or token.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import httpx
import pytest
import yaml

from app.api.auth import AuthSettings, mint_dev_token
from tests.conftest import REPO, free_port
from tests.timeutil import at, iso

pytestmark = [pytest.mark.db, pytest.mark.bluesky]

OPS = REPO / "ops" / "prometheus"


def _promtool(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["promtool", *args], capture_output=True, text=True, timeout=60)


def test_promtool_accepts_the_scrape_config_and_the_alert_rules():
    config = _promtool("check", "config", str(OPS / "prometheus.yml"))
    assert config.returncode == 0, config.stdout + config.stderr
    rules = _promtool("check", "rules", str(OPS / "alerts.yml"))
    assert rules.returncode == 0, rules.stdout + rules.stderr
    assert "SUCCESS: 6 rules found" in rules.stdout
    names = {
        r["alert"] for g in yaml.safe_load((OPS / "alerts.yml").read_text())["groups"] for r in g["rules"]
    }
    assert names == {
        "ContractQueueTooOld",
        "AirspaceLockWaitHigh",
        "OutboxDeliveryFailures",
        "NonconformingFlights",
        "WorkerDown",
        "Http5xxRate",
    }


def test_each_alert_fires_on_the_series_that_mean_it_and_not_on_healthy_ones():
    tested = _promtool("test", "rules", str(OPS / "alerts_test.yml"))
    assert tested.returncode == 0, tested.stdout + tested.stderr
    assert "SUCCESS" in tested.stdout


def _test_config(tmp: Path, api: str, worker: str) -> Path:
    """ops/prometheus/prometheus.yml with the test's targets and a 1 s scrape interval, in ``tmp``."""
    conf = yaml.safe_load((OPS / "prometheus.yml").read_text())
    conf["global"] = {"scrape_interval": "1s", "evaluation_interval": "1s"}
    jobs = {job["job_name"]: job for job in conf["scrape_configs"]}
    jobs["uam-api"]["static_configs"] = [{"targets": [api], "labels": {"role": "api"}}]
    worker_job = jobs["uam-worker"]
    for sd in ("dns_sd_configs", "file_sd_configs"):
        worker_job.pop(sd)
    worker_job["static_configs"] = [{"targets": [worker]}]
    shutil.copy(OPS / "alerts.yml", tmp / "alerts.yml")
    path = tmp / "prometheus.yml"
    path.write_text(yaml.safe_dump(conf))
    checked = _promtool("check", "config", str(path))
    assert checked.returncode == 0, checked.stdout + checked.stderr
    return path


def _query(prom: str, expr: str) -> float | None:
    r = httpx.get(f"{prom}/api/v1/query", params={"query": expr}, timeout=5)
    r.raise_for_status()
    result = r.json()["data"]["result"]
    return float(result[0]["value"][1]) if result else None


def _wait_for(prom: str, expr: str, minimum: float, timeout_s: float = 90) -> float:
    deadline = time.monotonic() + timeout_s
    value = None
    while time.monotonic() < deadline:
        value = _query(prom, expr)
        if value is not None and value >= minimum:
            return value
        time.sleep(0.5)
    raise AssertionError(f"{expr} = {value} after {timeout_s} s (want >= {minimum})")


def _log_lines(path: Path) -> list[dict]:
    out = []
    for line in path.read_text().splitlines():
        if line.startswith("{"):
            out.append(json.loads(line))
    return out


def test_real_prometheus_scrapes_api_and_worker_and_the_request_id_reaches_the_worker_log(
    processes, tmp_path: Path
):
    keys = tmp_path / "keys"
    auth_env = {"AUTH_MODE": "dev", "AUTH_DEV_KEY_DIR": str(keys), "LOG_FORMAT": "json"}
    api_port, worker_port, prom_port = free_port(), free_port(), free_port()
    base = processes.api(port=api_port, **auth_env)
    processes.worker(WORKER_METRICS_PORT=str(worker_port), **auth_env)
    config = _test_config(tmp_path, f"127.0.0.1:{api_port}", f"127.0.0.1:{worker_port}")
    prom_log = open(tmp_path / "prometheus.log", "w")  # noqa: SIM115 (closed with the process)
    prom = subprocess.Popen(
        [
            "prometheus",
            f"--config.file={config}",
            f"--storage.tsdb.path={tmp_path / 'tsdb'}",
            f"--web.listen-address=127.0.0.1:{prom_port}",
        ],
        stdout=prom_log,
        stderr=subprocess.STDOUT,
    )
    processes.procs.append(prom)  # stopped with the service processes
    prom_url = f"http://127.0.0.1:{prom_port}"

    owner = f"owner-{uuid.uuid4().hex}"
    token = AuthSettings(mode="dev", dev_key_dir=keys)
    bearer = mint_dev_token(token, owner)
    request_id = f"client-{uuid.uuid4().hex}"
    t0 = at(hours=24)
    body = {
        "origin": "0",
        "destination": "2",
        "earliest_departure": iso(t0),
        "latest_departure": iso(t0 + 300),
        "cruise_speed_mps": 15,
        "monte_carlo": {"aircraft": 20, "seed": 1},
    }
    r = httpx.post(
        f"{base}/operations",
        params={"wait": "true", "timeout": 240},
        json=body,
        headers={"Authorization": f"Bearer {bearer}", "X-Request-ID": request_id},
        timeout=270,
    )
    assert r.status_code in (201, 202), r.text
    assert r.headers["x-request-id"] == request_id
    op = r.json()
    assert op["state"] == "Accepted", op

    # Prometheus scraped both processes and answers the counts.
    assert _wait_for(prom_url, 'sum(up{job="uam-api"})', 1) == 1
    assert _wait_for(prom_url, 'sum(up{job="uam-worker"})', 1) == 1
    assert _wait_for(prom_url, "sum(uam_plan_duration_seconds_count)", 1) >= 1
    assert _wait_for(prom_url, "sum(uam_contract_job_duration_seconds_count)", 1) >= 1
    assert _wait_for(prom_url, 'sum(uam_operations{state="Accepted"})', 1) >= 1
    rules = httpx.get(f"{prom_url}/api/v1/rules", timeout=5).json()["data"]["groups"]
    assert sum(len(g["rules"]) for g in rules) == 6

    # The request id, in the API's lines and in the worker's lines for the job it queued.
    api_lines = _log_lines(tmp_path / f"api-{api_port}.log")
    assert any(line.get("request_id") == request_id for line in api_lines), api_lines[-5:]
    worker_log = next(p for p in tmp_path.glob("worker-*.log"))
    deadline = time.monotonic() + 20
    while True:
        worker_lines = _log_lines(worker_log)
        mine = [line for line in worker_lines if line.get("request_id") == request_id]
        if mine or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert mine, worker_lines[-10:]
    assert {line.get("operation_id") for line in mine} == {op["id"]}
    assert all(line.get("job_id") == op["job"]["id"] for line in mine)
    assert all({"time", "level", "logger", "message"} <= set(line) for line in mine)

    # No operation id, owner or token in either process's metrics.
    for text in (
        httpx.get(f"{base}/metrics", timeout=10).text,
        httpx.get(f"http://127.0.0.1:{worker_port}/metrics", timeout=10).text,
    ):
        assert "uam_" in text
        for secret in (op["id"], owner, bearer, request_id):
            assert secret not in text
