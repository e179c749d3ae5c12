"""Request ids, JSON log lines and ``GET /metrics`` in-process (TestClient, real PostGIS)."""

from __future__ import annotations

import json
import logging
import re

import pytest
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from app.observability import context
from app.observability.logs import ContextFilter, JsonFormatter, TextFormatter
from tests.timeutil import at, iso

pytestmark = pytest.mark.db


@pytest.fixture
def client(container):
    from app.api.app import create_app

    with TestClient(create_app(container=container)) as c:
        yield c


def _intent() -> dict:
    t0 = at(hours=24)
    return {
        "origin": "0",
        "destination": "2",
        "earliest_departure": iso(t0),
        "latest_departure": iso(t0 + 300),
        "cruise_speed_mps": 15,
    }


def _samples(text: str) -> dict[str, list]:
    out: dict[str, list] = {}
    for family in text_string_to_metric_families(text):
        for s in family.samples:
            out.setdefault(s.name, []).append(s)
    return out


def test_every_answer_carries_the_clients_request_id_or_a_new_one(client):
    for path, status in (("/healthz", 200), ("/nowhere", 404), ("/operations/not-a-uuid", 422)):
        r = client.get(path, headers={"X-Request-ID": "abc-123"})
        assert r.status_code == status
        assert r.headers["x-request-id"] == "abc-123"
    made = client.get("/healthz").headers["x-request-id"]
    assert re.fullmatch(r"[0-9a-f]{32}", made)
    assert client.get("/healthz").headers["x-request-id"] != made
    # a value that is no plain token (too long, spaces, quotes) is replaced, never echoed
    for bad in ("x" * 129, "two words", 'quo"te'):
        got = client.get("/healthz", headers={"X-Request-ID": bad}).headers["x-request-id"]
        assert got != bad and re.fullmatch(r"[0-9a-f]{32}", got)


def test_a_submitted_intent_is_logged_with_its_request_and_operation_and_queues_the_request_id(
    client, container, caplog
):
    caplog.set_level(logging.INFO)
    caplog.handler.addFilter(ContextFilter())  # as the processes' handler (app.observability.logs)
    r = client.post("/operations", json=_intent(), headers={"X-Request-ID": "req-42"})
    assert r.status_code in (201, 202), r.text
    op = r.json()
    assert op["state"] == "Planned"
    lines = [rec for rec in caplog.records if getattr(rec, "request_id", None) == "req-42"]
    assert lines, [rec.getMessage() for rec in caplog.records]
    assert any(getattr(rec, "operation_id", None) == op["id"] for rec in lines)
    from sqlalchemy import text

    with container.engine.connect() as conn:
        args = conn.execute(
            text("SELECT args FROM procrastinate_jobs WHERE id = :id"), {"id": op["job"]["id"]}
        ).scalar_one()
    assert args == {"operation_id": op["id"], "request_id": "req-42"}


def test_metrics_name_routes_by_template_and_never_an_operation_id_or_owner(client):
    r = client.post("/operations", json=_intent())
    op = r.json()
    assert client.get(f"/operations/{op['id']}").status_code == 200
    metrics = client.get("/metrics")
    assert metrics.status_code == 200
    assert metrics.headers["content-type"].startswith("text/plain")
    text = metrics.text
    assert op["id"] not in text and "anonymous" not in text
    samples = _samples(text)
    routes = {s.labels["route"] for s in samples["uam_http_request_duration_seconds_count"]}
    assert {"/operations", "/operations/{operation_id}"} <= routes
    ops = {s.labels["state"]: s.value for s in samples["uam_operations"]}
    assert ops["Planned"] >= 1 and set(ops) >= {"Accepted", "Nonconforming", "Rejected"}
    assert samples["uam_contract_queue_depth"][0].value >= 1
    assert samples["uam_contract_queue_oldest_age_seconds"][0].value >= 0
    assert sum(s.value for s in samples["uam_plan_duration_seconds_count"]) >= 1
    waits = {s.labels["use_case"] for s in samples["uam_airspace_lock_wait_seconds_count"]}
    assert "operations.submit" in waits
    assert "uam_airspace_lock_hold_seconds_count" in samples
    assert samples["uam_database_scrape_ok"][0].value == 1
    assert "uam_db_pool_connections_in_use" in samples and "uam_build_info" in samples
    assert "process_resident_memory_bytes" in samples


def test_json_and_text_log_lines_carry_the_bound_ids():
    record = logging.LogRecord("app.x", logging.WARNING, __file__, 1, "hello %s", ("world",), None)
    with context.bound(request="r-1", operation="op-9", job=7):
        ContextFilter().filter(record)
    line = json.loads(JsonFormatter().format(record))
    assert line["message"] == "hello world" and line["level"] == "WARNING" and line["logger"] == "app.x"
    assert (line["request_id"], line["operation_id"], line["job_id"]) == ("r-1", "op-9", 7)
    assert line["time"].endswith("+00:00")
    assert "[request=r-1 operation=op-9 job=7]: hello world" in TextFormatter().format(record)
    assert context.request_id.get() is None and context.job_id.get() is None  # unbound after the block


def test_an_unexpected_error_is_a_problem_500_with_the_request_id_and_counted(container, caplog):
    from app.api.app import create_app

    app = create_app(container=container)

    @app.get("/boom-for-test/{operation_id}")
    def boom(operation_id: str) -> None:
        raise RuntimeError("a bug")

    caplog.handler.addFilter(ContextFilter())
    with TestClient(app, raise_server_exceptions=False) as c:
        r = c.get("/boom-for-test/op-7", headers={"X-Request-ID": "req-500"})
        assert r.status_code == 500
        assert r.headers["content-type"] == "application/problem+json"
        assert r.headers["x-request-id"] == "req-500"
        assert r.json()["title"] == "Internal error"
        samples = _samples(c.get("/metrics").text)
    assert any(
        s.labels == {"method": "GET", "route": "/boom-for-test/{operation_id}", "status": "500"}
        and s.value >= 1
        for s in samples["uam_http_request_duration_seconds_count"]
    )
    [line] = [rec for rec in caplog.records if rec.getMessage().startswith("unexpected error on")]
    assert (line.request_id, line.operation_id) == ("req-500", "op-7")  # the path's {operation_id}
