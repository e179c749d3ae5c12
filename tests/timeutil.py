"""Times for tests, relative to now (never a calendar date: a fixed date is a time bomb for the suite).

``at(h)`` is POSIX seconds ``h`` hours from now, rounded down to a whole minute, so that derived times
format without fractions; ``iso(t)`` is the RFC 3339 form the API accepts and ``iso_ms(t)`` the
millisecond form it answers with.
"""

from __future__ import annotations

import time
from datetime import UTC, datetime


def at(hours: float = 0.0, seconds: float = 0.0, base: float | None = None) -> float:
    """POSIX seconds ``hours`` h plus ``seconds`` s from ``base`` (default: now, floored to the minute)."""
    if base is None:
        base = float(int(time.time() // 60) * 60)
    return base + hours * 3600.0 + seconds


def iso(t: float) -> str:
    """RFC 3339, whole seconds, UTC ('Z')."""
    return datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def iso_ms(t: float) -> str:
    """RFC 3339 with milliseconds, as the API and the F3548 wire types format times."""
    return (
        datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%dT%H:%M:%S.") + f"{int(round(t * 1000)) % 1000:03d}Z"
    )


def in_hours(hours: float, seconds: float = 0.0) -> str:
    """RFC 3339 of ``hours`` h (plus ``seconds`` s) from now, on a whole minute."""
    return iso(at(hours, seconds))
