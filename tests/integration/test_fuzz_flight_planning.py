"""Schemathesis over the flight_planning v1 endpoints and POST /uss/v1/reports (real PostGIS, dev tokens).

The OpenAPI document is the one the running app serves (so this test does not depend on the committed
``openapi/openapi.json`` being regenerated). Checks: no 5xx, every response as documented.
"""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from app.api.auth import ALL_SCOPES, AuthSettings, mint_dev_token

pytestmark = [pytest.mark.db]


def test_schemathesis_over_the_flight_planning_endpoints(processes, tmp_path):
    keys = tmp_path / "keys"
    base = processes.api(AUTH_MODE="dev", AUTH_DEV_KEY_DIR=str(keys))
    token = mint_dev_token(AuthSettings(mode="dev", dev_key_dir=keys), "fuzzer", ALL_SCOPES)
    cmd = [
        sys.executable,
        "-m",
        "schemathesis.cli",
        "run",
        f"{base}/openapi.json",
        "--url",
        base,
        "-H",
        f"Authorization: Bearer {token}",
        "--include-path-regex",
        "^/(flight_planning/v1/|uss/v1/reports)",
        "--checks",
        "not_a_server_error,response_schema_conformance",
        "--max-examples",
        "40",
        "--max-time",
        "45",  # seconds: every operation is still reached (asserted below from the summary)
        "--seed",
        "1",
        "--request-timeout",
        "30",
        "--generation-database",
        "none",
        "--workers",
        "1",
        "--no-color",
        "--output-truncate",
        "true",
    ]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=tmp_path)
    print(run.stdout[-20000:], run.stderr[-4000:])  # shown by pytest when the test fails
    # the filter selected the 6 new operations: 5 of flight_planning v1 and POST /uss/v1/reports
    assert "Selected: 6/" in run.stdout
    assert run.returncode == 0, "schemathesis found failures (see the captured output)"
    # the time budget still reaches every selected operation, in every phase but the examples
    reached = re.search(r"Selected: (\d+)/\d+\s+Tested: (\d+)", run.stdout)
    assert reached and reached.group(1) == reached.group(2), "not every operation was tested"
    assert all(f"✅ {phase}" in run.stdout for phase in ("Coverage", "Fuzzing", "Stateful"))
