"""No time bombs: tests, benchmarks and README examples must not name a future calendar date.

A literal date in the future becomes a past date one day, and ``validate_intent`` then refuses the
intents built from it: the suite would start failing on its own. Times are made relative to now
(``tests/timeutil.py``). This test scans for ISO dates (YYYY-MM-DD) and underscore-grouped POSIX
timestamps (e.g. 1_800_000_000) later than today.
"""

from __future__ import annotations

import re
import time
from datetime import UTC, date, datetime
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ISO_DATE = re.compile(r"(?<!\d)(\d{4})-(\d{2})-(\d{2})(?!\d)")
GROUPED_EPOCH = re.compile(r"\b(\d)_(\d{3})_(\d{3})_(\d{3})(?:\.\d+)?\b")


def scanned_files() -> list[Path]:
    files = [*(REPO / "tests").rglob("*.py"), *(REPO / "benchmarks").glob("*.py"), REPO / "README.md"]
    return sorted(f for f in files if f.is_file())


def future_dates(text: str, today: date, now: float) -> list[str]:
    """The literal dates and grouped timestamps in ``text`` that lie after ``today`` / ``now``."""
    found = []
    for m in ISO_DATE.finditer(text):
        try:
            d = date(int(m[1]), int(m[2]), int(m[3]))
        except ValueError:
            continue  # not a real date (e.g. an invalid-date test input such as 2027-13-45)
        if d > today:
            found.append(m[0])
    for m in GROUPED_EPOCH.finditer(text):
        t = float("".join(m.groups()))
        if t > now:
            found.append(f"{m[0]} ({datetime.fromtimestamp(t, UTC):%Y-%m-%d})")
    return found


def test_the_scanner_finds_a_future_date_and_a_future_timestamp():
    today, now = date(2030, 1, 1), datetime(2030, 1, 1, tzinfo=UTC).timestamp()
    text = 'T = "2031-02-03T10:00:00Z"; OLD = "2029-12-31"; BAD = "2031-13-45"; E = 2_000_000_000.0'
    assert future_dates(text, today, now) == ["2031-02-03", "2_000_000_000.0 (2033-05-18)"]


def test_no_future_calendar_date_in_tests_benchmarks_or_readme():
    today, now = datetime.now(UTC).date(), time.time()
    offenders = {
        str(f.relative_to(REPO)): hits
        for f in scanned_files()
        if f.name != Path(__file__).name and (hits := future_dates(f.read_text(), today, now))
    }
    assert offenders == {}, f"make these times relative to now (tests/timeutil.py): {offenders}"
