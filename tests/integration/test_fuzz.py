"""Schemathesis against the committed openapi/openapi.json with the server running (real PostGIS).

Bounded in examples and time. Checks: no 5xx and every response conforms to the documented schema.
The server runs with real dev-key tokens (the fuzzer sends a token with every scope) and a short
``?wait`` bound, since no worker runs to decide contracts.
"""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from app.api.auth import ALL_SCOPES, AuthSettings, mint_dev_token
from tests.conftest import REPO

pytestmark = [pytest.mark.db]


def test_schemathesis_finds_no_server_error_and_no_schema_violation(processes, tmp_path):
    keys = tmp_path / "keys"
    env = {
        "AUTH_MODE": "dev",
        "AUTH_DEV_KEY_DIR": str(keys),
        "API_MAX_WAIT_S": "2",
        "API_DEFAULT_WAIT_S": "1",
    }
    base = processes.api(**env)
    token = mint_dev_token(AuthSettings(mode="dev", dev_key_dir=keys), "fuzzer", ALL_SCOPES)
    cmd = [
        sys.executable,
        "-m",
        "schemathesis.cli",
        "run",
        str(REPO / "openapi" / "openapi.json"),
        "--url",
        base,
        "-H",
        f"Authorization: Bearer {token}",
        "--checks",
        "not_a_server_error,response_schema_conformance",
        "--max-examples",
        "15",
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
        "--exclude-path",
        "/readyz",  # its documented 503 answer means "not ready" (no worker runs here), not an error
        "--exclude-path",
        "/events",  # an endless server-sent stream (tests/api/test_flight_api.py reads it with once=true)
        "--no-color",
        "--output-truncate",
        "true",
    ]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=900, cwd=tmp_path)
    print(run.stdout[-20000:], run.stderr[-4000:])  # shown by pytest when the test fails
    assert run.returncode == 0, "schemathesis found failures (see the captured output)"
    # the time budget still reaches every selected operation, in every phase but the examples
    reached = re.search(r"Selected: (\d+)/\d+\s+Tested: (\d+)", run.stdout)
    assert reached and reached.group(1) == reached.group(2), "not every operation was tested"
    assert all(f"✅ {phase}" in run.stdout for phase in ("Coverage", "Fuzzing", "Stateful"))
