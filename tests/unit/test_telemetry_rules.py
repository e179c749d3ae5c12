"""Telemetry batch validation and the F3548 accuracy enumerations (no database)."""

from __future__ import annotations

import math

import pytest

from app.services.errors import InvalidInput
from app.services.flight.telemetry import validate
from app.services.records.flight import PositionReport
from app.services.uss.telemetry import accuracy_h, accuracy_v
from app.settings import ConformanceSettings

NOW = 1_000_000.0
S = ConformanceSettings(max_batch=5, max_future_s=5.0)


def rep(**kw: float) -> PositionReport:
    base = {"time": NOW - 1.0, "lon": -77.0, "lat": 38.9, "altitude_m": 90.0}
    return PositionReport(**{**base, **kw})


def problems(reports: list[PositionReport]) -> list[str]:
    with pytest.raises(InvalidInput) as err:
        validate(reports, S, NOW)
    return err.value.problems


def test_a_good_batch_passes():
    validate([rep(time=NOW - k) for k in range(5)], S, NOW)
    validate([rep(time=NOW + 5.0, ground_speed_mps=15.0, track_deg=359.0, accuracy_h_m=3.0)], S, NOW)


@pytest.mark.parametrize(
    ("bad", "word"),
    [
        ({"lon": 181.0}, "lon must be"),
        ({"lat": -90.5}, "lat"),
        ({"altitude_m": math.nan}, "not a finite number: altitude_m"),
        ({"lon": math.inf}, "not a finite number: lon"),
        ({"time": NOW + 6.0}, "in the future"),
        ({"altitude_m": 30_000.0}, "altitude_m must be"),
        ({"ground_speed_mps": -1.0}, "ground_speed_mps"),
        ({"track_deg": 361.0}, "track_deg"),
        ({"accuracy_h_m": -0.1}, "accuracy_h_m"),
        ({"accuracy_v_m": math.nan}, "accuracy_v_m"),
    ],
)
def test_each_bad_field_is_named_with_its_report(bad, word):
    got = problems([rep(time=NOW - 2.0), rep(**bad)])
    assert len(got) == 1 and got[0].startswith("reports[1]") and word in got[0], got


def test_batch_size_empty_and_duplicate_times():
    assert "at most 5" in problems([rep(time=NOW - k) for k in range(6)])[0]
    assert "at least one" in problems([])[0]
    assert "same time" in problems([rep(), rep()])[0]


def test_accuracy_enumerations_take_the_tightest_class_that_holds():
    assert accuracy_h(None) == "HAUnknown" and accuracy_v(None) == "VAUnknown"
    assert accuracy_h(0.5) == "HA1m" and accuracy_h(3.0) == "HA3m" and accuracy_h(3.1) == "HA10m"
    assert accuracy_h(50.0) == "HA005NM" and accuracy_h(1e6) == "HA10NMPlus"
    assert accuracy_v(2.0) == "VA3m" and accuracy_v(40.0) == "VA45m" and accuracy_v(200.0) == "VA150mPlus"
