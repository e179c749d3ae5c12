"""The worker's nice level (WORKER_NICE): applied before BlueSky starts, never raised back."""

from __future__ import annotations

import subprocess
import sys

from app.settings import WorkerSettings

PROBE = """
import os, sys
from app.bootstrap import lower_priority
before = os.nice(0)
zero = lower_priority(0)
got = lower_priority(7)
again = lower_priority(3)
child = os.popen(sys.executable + ' -c "import os; print(os.nice(0))"').read().strip()
print(before, zero, got, again, child)
"""


def test_the_level_is_applied_never_lowered_and_inherited_by_children() -> None:
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True)
    before, zero, got, again, child = (int(x) for x in out.stdout.split())
    assert (before, zero) == (0, 0)  # 0 leaves the process alone
    assert got == 7  # raised to the level
    assert again == 7  # a lower level leaves it alone
    assert child == 7  # a process started later (BlueSky) inherits it


def test_the_default_lowers_the_worker() -> None:
    assert WorkerSettings().nice == 10
