"""No conflict under any interleaving: concurrent clients, two API processes, two workers.

16 clients submit intents over crossing routes with overlapping departure windows, through HTTP with
real dev-key tokens, to two ``python -m app serve`` processes; two ``python -m app worker`` processes
fit the contracts. Every intent must end Accepted or Rejected with a reason (0 lost, 0 stuck, 0 5xx),
and an independent pairwise check of all Accepted contracts' published F3548 Volume4Ds finds 0
conflicts. The intent count is kept to 32 here (Monte-Carlo contracts take seconds each on a shared
2-core machine); ``benchmarks/concurrency.py`` runs the full 200.
"""

from __future__ import annotations

import math
import time

import pytest

from app.api.auth import SCOPE_STRATEGIC_COORDINATION, AuthSettings, mint_dev_token
from benchmarks.concurrency import make_intents, published_volumes, run_load, summarize

pytestmark = [pytest.mark.db, pytest.mark.bluesky]

INTENTS = 32
CLIENTS = 16


def test_concurrent_clients_two_apis_two_workers_no_conflict(processes, tmp_path):
    keys = tmp_path / "keys"
    auth = AuthSettings(mode="dev", dev_key_dir=keys)
    env = {"AUTH_MODE": "dev", "AUTH_DEV_KEY_DIR": str(keys)}
    bases = [processes.api(**env), processes.api(**env)]
    processes.worker(**env)
    processes.worker(**env)
    tokens = [mint_dev_token(auth, f"operator-{k}") for k in range(CLIENTS)]
    t0 = math.floor(time.time() / 3600.0) * 3600.0 + 2 * 86400.0
    intents = make_intents(INTENTS, t0, aircraft=5, spread_s=600.0)

    res = run_load(bases, tokens, intents, CLIENTS, wait_s=900.0)

    accepted = [i for i, o in res.ops.items() if o["state"] == "Accepted"]
    uss = mint_dev_token(auth, "auditor", [SCOPE_STRATEGIC_COORDINATION])
    s = summarize(res, INTENTS, published_volumes(bases[1], uss, accepted))
    assert s["lost"] == 0 and not res.failed_submissions, (
        res.statuses,
        res.failed_submissions[:5],
        res.refused[:3],
    )
    assert s["stuck"] == 0
    assert s["http_5xx"] == 0, res.server_errors
    assert s["rejected_without_reason"] == 0
    assert s["accepted"] >= 2  # the check below is not vacuous
    assert s["accepted"] + s["rejected"] == INTENTS
    assert s["conflicting_pairs"] == 0
