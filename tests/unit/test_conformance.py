"""Conformance monitor (app/domain/flight/conformance.py): checks, state machine, off-nominal volumes.

A straight 1-km route east along y = 0 at 10 m/s from t = 1000 s, OVs of 10 s: 40-m-wide boxes around
the nominal position (+-30 m along track), altitude 90-110 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from shapely.geometry import Point, box

from app.domain.flight.conformance import (
    ConformanceSettings,
    Reports,
    Schedule,
    ViolationKind,
    check_reports,
    gap_violation,
)
from app.domain.flight.model import FlightModel
from app.domain.flight.off_nominal import needs_new_off_nominal, off_nominal_volume
from app.domain.flight.states import FlightState, next_state, run_batch
from app.domain.volumes import OperationalVolume

DEP, V = 1000.0, 10.0
SETTINGS = ConformanceSettings(
    lateral_slack_m=5.0, vertical_slack_m=5.0, max_gap_s=10.0, contingent_after_s=30.0
)


def model(tol: float | None = 30.0, radius: float = 10.0) -> FlightModel:
    return FlightModel(
        name="test",
        speed_mode="uniform",
        nominal_speed_mps=V,
        speed_min_mps=9.0,
        speed_max_mps=11.0,
        initial_radius_m=radius,
        schedule_keeping=tol is not None,
        along_track_tolerance_m=tol,
        altitude_lower_m=90.0,
        altitude_upper_m=110.0,
        inclusion=0.995,
        window_s=10.0,
    )


SCHEDULE = Schedule.from_cruise(np.array([[0.0, 0.0], [1000.0, 0.0]]), DEP, V)
OVS = [
    OperationalVolume(
        time_start=DEP + k * 10.0,
        time_end=DEP + (k + 1) * 10.0,
        footprint=box(k * 100.0 - 30.0, -20.0, (k + 1) * 100.0 + 30.0, 20.0),
        altitude_lower_m=90.0,
        altitude_upper_m=110.0,
    )
    for k in range(10)
]


def nominal(ts: np.ndarray, dx: float = 0.0, dy: float = 0.0, alt: float = 100.0, **kw: object) -> Reports:
    ts = np.asarray(ts, dtype=float)
    return Reports.of(ts, V * (ts - DEP) + dx, np.full(len(ts), dy), np.full(len(ts), alt), **kw)


def kinds(check) -> list[set[ViolationKind]]:
    return [{v.kind for v in vs} for vs in check.violations]


def test_nominal_flight_conforms_every_second():
    r = nominal(np.arange(DEP, DEP + 100.0, 1.0))
    check = check_reports(r, OVS, SCHEDULE, model(), SETTINGS)
    assert check.all() == []
    assert all(check.conforming)


def test_lateral_offset_beyond_the_footprint_is_outside_volume_with_its_distance():
    r = nominal([DEP + 20.0, DEP + 21.0], dy=45.0)  # footprint edge at y = 20: 25 m outside
    check = check_reports(r, OVS, SCHEDULE, model(), SETTINGS)
    assert kinds(check) == [{ViolationKind.OUTSIDE_VOLUME}] * 2
    assert check.violations[0][0].metres == pytest.approx(25.0)


def test_position_within_the_slack_or_reported_accuracy_conforms():
    assert check_reports(nominal([DEP + 20.0], dy=24.0), OVS, SCHEDULE, model(), SETTINGS).all() == []
    far = nominal([DEP + 20.0], dy=32.0)
    assert kinds(check_reports(far, OVS, SCHEDULE, model(), SETTINGS)) == [{ViolationKind.OUTSIDE_VOLUME}]
    noisy = nominal([DEP + 20.0], dy=32.0, accuracy_h_m=[15.0])
    assert check_reports(noisy, OVS, SCHEDULE, model(), SETTINGS).all() == []


def test_altitude_out_of_band():
    check = check_reports(nominal([DEP + 5.0], alt=130.0), OVS, SCHEDULE, model(), SETTINGS)
    assert kinds(check) == [{ViolationKind.ALTITUDE}]
    assert check_reports(nominal([DEP + 5.0], alt=113.0), OVS, SCHEDULE, model(), SETTINGS).all() == []


def test_no_valid_volume_after_the_contract_and_off_the_pad_before_the_departure():
    check = check_reports(nominal([DEP - 30.0, DEP + 150.0]), OVS, SCHEDULE, model(), SETTINGS)
    assert kinds(check)[0] == {ViolationKind.OFF_PAD} and ViolationKind.NO_VALID_VOLUME in kinds(check)[1]


def test_along_track_error_beyond_tolerance_is_a_schedule_violation_both_ways():
    # 40 m behind / ahead at t = 50 s: inside the footprint (boxes reach 30 m past their window) for
    # behind, but off schedule; tolerance 30 + slack 5 = 35 m
    behind = check_reports(nominal([DEP + 50.0], dx=-40.0), OVS, SCHEDULE, model(), SETTINGS)
    assert ViolationKind.SCHEDULE in kinds(behind)[0]
    assert "behind" in [v for v in behind.all() if v.kind is ViolationKind.SCHEDULE][0].detail
    ahead = check_reports(nominal([DEP + 50.0], dx=40.0), OVS, SCHEDULE, model(), SETTINGS)
    assert ViolationKind.SCHEDULE in kinds(ahead)[0]
    ok = check_reports(nominal([DEP + 50.0], dx=-30.0), OVS, SCHEDULE, model(), SETTINGS)
    assert ok.all() == []


def test_twice_the_tolerance_is_always_caught():
    for dx in (-60.0, 60.0):
        check = check_reports(nominal([DEP + 50.0], dx=dx), OVS, SCHEDULE, model(), SETTINGS)
        assert ViolationKind.SCHEDULE in kinds(check)[0]


def test_no_schedule_check_without_schedule_keeping():
    check = check_reports(nominal([DEP + 50.0], dx=-28.0), OVS, SCHEDULE, model(tol=None), SETTINGS)
    assert check.all() == []
    check = check_reports(nominal([DEP + 55.0], dx=-90.0), OVS, SCHEDULE, model(tol=None), SETTINGS)
    assert {v.kind for v in check.all()} == {ViolationKind.OUTSIDE_VOLUME}


def test_take_off_scatter_within_the_initial_radius_is_not_a_schedule_violation():
    # initial radius 40 m > tolerance 30 m: 38 m behind after take-off is within the promise (at
    # DEP + 11 s, past the pad's grace and 72 m from the origin: judged by the contract)
    check = check_reports(
        nominal([DEP + 11.0], dx=-38.0), OVS, SCHEDULE, model(tol=30.0, radius=40.0), SETTINGS
    )
    assert check.all() == []
    assert ViolationKind.SCHEDULE not in {v.kind for v in check.all()}


def test_gap_between_reports_and_from_the_previous_batch():
    r = nominal([DEP + 1.0, DEP + 2.0, DEP + 15.0])
    check = check_reports(r, OVS, SCHEDULE, model(), SETTINGS)
    assert kinds(check) == [set(), set(), {ViolationKind.GAP}]
    assert check.violations[2][0].seconds == pytest.approx(13.0)
    later = check_reports(nominal([DEP + 30.0]), OVS, SCHEDULE, model(), SETTINGS, previous_time=DEP + 15.0)
    assert kinds(later) == [{ViolationKind.GAP}]
    off = check_reports(r, OVS, SCHEDULE, model(), SETTINGS, check_gaps=False)
    assert off.all() == []


def test_reports_are_sorted_by_time():
    r = Reports.of([DEP + 3.0, DEP + 1.0, DEP + 2.0], [30.0, 10.0, 20.0], [0, 0, 0], [100, 100, 100])
    assert list(r.t) == [DEP + 1.0, DEP + 2.0, DEP + 3.0]
    assert list(r.x) == [10.0, 20.0, 30.0]


def test_progress_on_a_route_that_doubles_back_follows_the_schedule():
    # out 500 m east, back west 10 m north of the outbound leg: a point on the return leg at the
    # return time projects on the return leg, not the (nearer in space, far in time) outbound one
    wp = np.array([[0.0, 0.0], [500.0, 0.0], [500.0, 10.0], [0.0, 10.0]])
    s = Schedule.from_cruise(wp, 0.0, 10.0)
    t = np.array([80.0])  # 800 m along: 290 m back along the return leg, x = 210
    p = s.progress_of(np.array([210.0]), np.array([6.0]), s.nominal_progress(t), window_m=200.0)
    assert p[0] == pytest.approx(800.0, abs=1e-6)


def test_progress_before_the_origin_is_negative():
    p = SCHEDULE.progress_of(np.array([-20.0]), np.array([0.0]), np.array([0.0]), 100.0)
    assert p[0] == pytest.approx(-20.0)


def test_point_at_interpolates_along_the_route():
    s = Schedule.from_cruise(np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 50.0]]), 0.0, 10.0)
    assert s.point_at(120.0) == pytest.approx((100.0, 20.0))
    assert s.point_at(-5.0) == pytest.approx((0.0, 0.0))
    assert s.point_at(1e6) == pytest.approx((100.0, 50.0))


def test_schedule_validates_its_input():
    with pytest.raises(ValueError):
        Schedule(np.array([[0.0, 0.0]]), np.array([0.0]))
    with pytest.raises(ValueError):
        Schedule(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([5.0, 1.0]))


# ---------------------------------------------------------------- state machine


def test_activated_becomes_nonconforming_then_back():
    tr = next_state(FlightState.ACTIVATED, None, False, 10.0, 30.0)
    assert (tr.state, tr.nonconforming_since, tr.changed) == (FlightState.NONCONFORMING, 10.0, True)
    tr = next_state(FlightState.NONCONFORMING, 10.0, False, 20.0, 30.0)
    assert (tr.state, tr.nonconforming_since, tr.changed) == (FlightState.NONCONFORMING, 10.0, False)
    tr = next_state(FlightState.NONCONFORMING, 10.0, True, 21.0, 30.0)
    assert (tr.state, tr.nonconforming_since, tr.changed) == (FlightState.ACTIVATED, None, True)
    assert not next_state(FlightState.ACTIVATED, None, True, 22.0, 30.0).changed


def test_long_nonconformance_becomes_contingent_and_stays():
    tr = next_state(FlightState.NONCONFORMING, 10.0, False, 39.9, 30.0)
    assert tr.state is FlightState.NONCONFORMING
    tr = next_state(FlightState.NONCONFORMING, 10.0, False, 40.0, 30.0)
    assert (tr.state, tr.changed) == (FlightState.CONTINGENT, True)
    tr = next_state(FlightState.CONTINGENT, 10.0, True, 50.0, 30.0)
    assert (tr.state, tr.changed) == (FlightState.CONTINGENT, False)


def test_operator_declares_contingent():
    tr = next_state(FlightState.ACTIVATED, None, True, 5.0, 30.0, operator_contingent=True)
    assert (tr.state, tr.changed, tr.nonconforming_since) == (FlightState.CONTINGENT, True, 5.0)


def test_run_batch_reports_each_change_in_order():
    r = nominal(np.arange(DEP + 1.0, DEP + 8.0, 1.0))
    dy = np.array([0, 45, 45, 0, 0, 45, 0], dtype=float)
    r = Reports.of(r.t, r.x, dy, r.alt)
    check = check_reports(r, OVS, SCHEDULE, model(), SETTINGS)
    trs = run_batch(FlightState.ACTIVATED, None, check, r.t, 30.0)
    assert [(t.state, t.time) for t in trs] == [
        (FlightState.NONCONFORMING, DEP + 2.0),
        (FlightState.ACTIVATED, DEP + 4.0),
        (FlightState.NONCONFORMING, DEP + 6.0),
        (FlightState.ACTIVATED, DEP + 7.0),
    ]


def test_gap_violation_for_the_janitor():
    assert gap_violation(100.0, 50.0, 109.0, 10.0) is None
    v = gap_violation(100.0, 50.0, 111.0, 10.0)
    assert v is not None and v.kind is ViolationKind.GAP and v.seconds == pytest.approx(11.0)
    assert gap_violation(None, 50.0, 61.0, 10.0) is not None  # activated, never reported


# ---------------------------------------------------------------- off-nominal volumes


def test_off_nominal_volume_follows_the_stated_rule():
    s = ConformanceSettings(
        off_nominal_horizon_s=60.0, off_nominal_margin_m=20.0, off_nominal_vertical_margin_m=10.0
    )
    ov = off_nominal_volume(500.0, 100.0, -50.0, 80.0, 15.0, s, accuracy_h_m=3.0, accuracy_v_m=2.0)
    r = 15.0 * 60.0 + 3.0 + 20.0
    assert (ov.time_start, ov.time_end) == (500.0, 560.0)
    assert (ov.altitude_lower_m, ov.altitude_upper_m) == (68.0, 92.0)
    # contains the disc (every point reachable in the horizon), and not much more
    assert ov.footprint.contains(Point(100.0, -50.0).buffer(r - 1e-6, 64))
    assert ov.footprint.area <= math.pi * r * r * 1.02
    # where the aircraft can be at the horizon's end, flying straight at that speed, is inside
    for ang in np.linspace(0, 2 * math.pi, 12):
        p = Point(100.0 + 15.0 * 60.0 * math.cos(ang), -50.0 + 15.0 * 60.0 * math.sin(ang))
        assert ov.footprint.contains(p)


def test_off_nominal_volume_rejects_nonsense():
    with pytest.raises(ValueError):
        off_nominal_volume(0.0, float("nan"), 0.0, 80.0, 10.0, SETTINGS)
    with pytest.raises(ValueError):
        off_nominal_volume(0.0, 0.0, 0.0, 80.0, -1.0, SETTINGS)


def test_off_nominal_refresh_rule():
    s = ConformanceSettings(off_nominal_horizon_s=60.0, off_nominal_margin_m=20.0)
    ov = off_nominal_volume(0.0, 0.0, 0.0, 80.0, 10.0, s)  # radius 620 m
    assert needs_new_off_nominal(None, 0.0, 0.0, 0.0)
    assert not needs_new_off_nominal(ov, 20.0, 200.0, 0.0)
    assert needs_new_off_nominal(ov, 31.0, 0.0, 0.0)  # half the horizon passed
    assert needs_new_off_nominal(ov, 10.0, 400.0, 0.0)  # moved more than half the radius


@dataclass(frozen=True)
class _Plain:
    along_track_tolerance_m: float | None = 30.0
    initial_radius_m: float = 0.0


def test_any_promise_with_the_two_fields_will_do():
    check = check_reports(nominal([DEP + 50.0], dx=-40.0), OVS, SCHEDULE, _Plain(), SETTINGS)
    assert ViolationKind.SCHEDULE in {v.kind for v in check.all()}
