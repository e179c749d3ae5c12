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


LOCK_PROBE = """
import os, threading
from app.adapters.thread_priority import ThreadPriority
os.nice(10)  # the worker's level
seen = []
def holder():
    tid = threading.get_native_id()
    seen.append(os.getpriority(os.PRIO_PROCESS, tid))
    with ThreadPriority(0)():
        seen.append(os.getpriority(os.PRIO_PROCESS, tid))
        seen.append(os.getpriority(os.PRIO_PROCESS, threading.main_thread().native_id))
    seen.append(os.getpriority(os.PRIO_PROCESS, tid))
t = threading.Thread(target=holder)
t.start(); t.join()
print(*seen)
"""


def test_the_lock_holder_runs_at_the_lock_level_alone_and_goes_back() -> None:
    """WORKER_LOCK_NICE: inside, the thread (only it) runs at the lock level; after, at its own again
    (run as root here, as the worker runs in CI; without CAP_SYS_NICE the thread would keep 10)."""
    out = subprocess.run([sys.executable, "-c", LOCK_PROBE], capture_output=True, text=True, check=True)
    before, inside, main_inside, after = (int(x) for x in out.stdout.split())
    assert (before, inside, main_inside, after) == (10, 0, 10, 10)


def test_the_worker_holds_the_lock_at_the_api_level_by_default() -> None:
    assert WorkerSettings().lock_nice == 0
