"""The Prometheus adapter without a database: the port's figures, a worker's server and its target file."""

from __future__ import annotations

import json
import socket

import httpx
from prometheus_client import REGISTRY

from app.adapters.metrics import PrometheusMetrics, serve
from app.services.context import NoMetrics, caller_use_case
from app.services.process_ports import Metrics


def _value(name: str, **labels: str) -> float:
    return REGISTRY.get_sample_value(name, labels) or 0.0


def test_the_port_records_seconds_and_counts_under_bounded_labels():
    m: Metrics = PrometheusMetrics()
    none: Metrics = NoMetrics()  # both keep to the port (mypy checks the annotations)
    before = _value("uam_airspace_lock_wait_seconds_count", use_case="tests.x")
    m.lock_waited("tests.x", 0.002)
    none.lock_waited("tests.x", 0.002)
    assert _value("uam_airspace_lock_wait_seconds_count", use_case="tests.x") == before + 1
    refused = _value("uam_telemetry_reports_refused_total", reason="invalid_input")
    m.telemetry_refused(7, "InvalidInput")  # an error class name becomes snake case
    assert _value("uam_telemetry_reports_refused_total", reason="invalid_input") == refused + 7
    routes = _value("uam_plan_expansions_count", outcome="no_route")
    m.planned(0.01, 500, found=False)
    assert _value("uam_plan_expansions_count", outcome="no_route") == routes + 1


def test_the_use_case_is_the_calling_module():
    assert caller_use_case(0) == __name__


def test_a_worker_serves_its_metrics_writes_its_target_and_survives_a_taken_port(tmp_path):
    port, target = serve("127.0.0.1", 0, tmp_path)
    assert target is not None and json.loads(target.read_text()) == [
        {"targets": [f"127.0.0.1:{port}"], "labels": {"role": "worker"}}
    ]
    assert "uam_build_info" in httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=5).text
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        busy = taken.getsockname()[1]
        other, _ = serve("127.0.0.1", busy)
    assert other != busy
    assert httpx.get(f"http://127.0.0.1:{other}/metrics", timeout=5).status_code == 200
