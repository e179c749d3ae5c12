"""InterUSS's own client drives the service: ``interuss-monitoring`` (their ``V1FlightPlannerClient``
through their ``UTMClientSession``, and their F3548 ``DSSInstance`` client), unmodified, on Python 3.13.

The service runs as real API and worker processes on the real PostGIS with the DC scenario, in
``AUTH_MODE=dev``. The driver (``tests/interop/driver.py``) runs in the interop venv that
``scripts/interop_venv.sh`` builds (cached; the install script and ``make test`` build it first) and
prints JSON: each step with what the uss_qualifier scenario documents expect
(``../shared/interfaces/uss_qualifier/``) and what happened, the parse errors of their types and the
schema errors their validator found against the shared YAMLs. Our notifications go to the driver's
receiver, which checks the token as their mock_uss does, with ``aud`` the receiver's host name (the
InterUSS convention; ``USS_PEER_AUDIENCE``).
"""

from __future__ import annotations

import json
import os
import subprocess

import pytest

from tests.conftest import REPO, free_port

pytestmark = [pytest.mark.db]

#: The steps and their order (a step that disappears from the driver fails the test too).
STEPS = [
    "report_readiness",
    "clear_area (PrepareFlightPlanners)",
    "subscribe the receiver (PUT /subscriptions)",
    "plan flight 1 (priority 0)",
    "activate flight 1",
    "flight 1 shared (F3548 details)",
    "plan flight 2 over flight 1, equal priority",
    "plan flight 2 over flight 1, priority 100",
    "get_user_notifications (flight 2 planned in conflict)",
    "end flight 1 (DELETE)",
    "Hypothetical plan of flight 1 under flight 2",
    "only flight 2 shared",
    "control USS notifies its intent over flight 2 (their F3548 client)",
    "get_user_notifications (SCD0095: the peer's intent meets flight 2)",
    "control USS notifies its removal",
    "activate flight 2",
    "telemetry GET of flight 2, activated (nominal)",
    "flight 2 off-nominal",
    "telemetry GET of flight 2, nonconforming, no report yet",
    "end flight 2 (DELETE)",
    "DELETE an unknown flight",
    "clear_area (cleanup)",
    "area is clear (DSS query)",
    "notifications of intent 1 (their token check, type, utm.yaml)",
    "notifications of intent 2 (their token check, type, utm.yaml)",
    "notification tokens refused by their validator",
    "unsubscribe (DELETE /subscriptions)",
]


def interop_venv() -> subprocess.Popen:
    """Start scripts/interop_venv.sh (it builds the venv only when its pin changed or it is missing)."""
    script = REPO / "scripts" / "interop_venv.sh"
    return subprocess.Popen(["bash", str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def venv_python(p: subprocess.Popen) -> str:
    """The interop venv's Python, printed by the script on its last line."""
    out, err = p.communicate(timeout=1800)
    assert p.returncode == 0, f"the interop venv could not be made: {err[-2000:]}"
    return out.strip().splitlines()[-1]


def test_interuss_client_drives_the_flight_planning_interface(processes, tmp_path):
    venv = interop_venv()  # meanwhile the service starts
    keys = tmp_path / "keys"
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    env = {
        "AUTH_MODE": "dev",
        "AUTH_DEV_KEY_DIR": str(keys),
        "USS_BASE_URL": base,
        "USS_ALLOW_SAME_PRIORITY_CONFLICTS": "false",
        "USS_NOTIFY_BASE_DELAY_S": "0.2",
        "USS_PEER_AUDIENCE": "127.0.0.1",  # the receiver's host name, as InterUSS's USSs expect
    }
    try:
        processes.worker(**env)  # starts in the background while the API comes up
        processes.api(port=port, **env)
    finally:
        python = venv_python(venv)

    driver_env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | env
    done = subprocess.run(
        [
            python,
            str(REPO / "tests" / "interop" / "driver.py"),
            "--base-url",
            base,
            "--key-dir",
            str(keys),
            "--peer-audience",
            "127.0.0.1",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=driver_env,
        timeout=600,
    )
    assert done.stdout.strip(), f"the driver printed nothing (exit {done.returncode}): {done.stderr[-3000:]}"
    out = json.loads(done.stdout)
    failed = [s for s in out["steps"] if not s["ok"]]
    assert not failed, json.dumps(failed, indent=1)
    assert [s["step"] for s in out["steps"]] == STEPS
    assert out["parse_errors"] == []
    assert out["schema"]["errors"] == []
    assert out["schema"]["validated"] >= 40  # every request, response and notification body with a schema
    # their client asked for the scopes it asks a real USS for, and DELETE took its plan-scoped token
    assert "interuss.flight_planning.plan" in out["tokens_minted"]
    assert done.returncode == 0, done.stderr[-3000:]
    n, bodies = len(out["steps"]), out["schema"]["validated"]
    print(f"\nInterUSS client: {n} steps, {bodies} bodies validated, driver {out['elapsed_s']} s")
