"""The pad phase of the conformance monitor (app/domain/flight/conformance.py): before take-off.

The route and contract of tests/unit/test_conformance.py: east along y = 0 from the origin (0, 0) at
10 m/s, departure DEP; take-off disc 10 m (+ 5 m slack); CONFORMANCE_MAX_GAP_S 10 s, departure grace
10 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.domain.flight.conformance import AIR, PAD, Reports, ViolationKind, check_reports, gap_violation
from app.domain.flight.states import (
    CONTINGENT_IS_FINAL,
    FlightState,
    Transition,
    next_state,
    reason_for,
    run_batch,
)
from tests.unit.test_conformance import DEP, OVS, SCHEDULE, SETTINGS, kinds, model, nominal

GAP = SETTINGS.max_gap_s
GRACE = SETTINGS.departure_grace_s


def pad(ts, dx: float = 3.0, dy: float = -4.0, alt: float = 100.0) -> Reports:
    """Reports of an aircraft waiting on its pad, (dx, dy) metres from the origin."""
    ts = np.asarray(ts, dtype=float)
    return Reports.of(ts, np.full(len(ts), dx), np.full(len(ts), dy), np.full(len(ts), alt))


def check(r: Reports, previous: float | None = None):
    return check_reports(r, OVS, SCHEDULE, model(), SETTINGS, previous_time=previous)


def test_reports_on_the_pad_conform_before_any_volume_is_valid():
    # 20 s before the departure no OV is valid; the take-off disc rule holds instead
    assert check(pad(np.arange(DEP - 20.0, DEP, 1.0))).all() == []
    assert check(pad([DEP - 5.0], dx=14.0, dy=0.0)).all() == []  # 10 m disc + 5 m slack
    assert check(pad([DEP - 5.0], alt=0.0)).all() == []  # on the ground, below the band


def test_off_the_pad_before_the_departure_is_nonconforming_in_the_pad_phase():
    c = check(pad([DEP - 5.0], dx=40.0, dy=0.0))
    assert kinds(c) == [{ViolationKind.OFF_PAD}]
    v = c.all()[0]
    assert v.phase == PAD and v.metres == pytest.approx(30.0) and "take-off disc" in v.detail
    above = check(pad([DEP - 5.0], alt=200.0)).all()
    assert [x.kind for x in above] == [ViolationKind.OFF_PAD] and "altitude" in above[0].detail


def test_silence_on_the_pad_is_no_gap_until_departure_plus_max_gap():
    activated = DEP - 20.0
    # the janitor: silent since the activation, 30 s of it by DEP + GAP; Nonconforming only after it
    for now in (DEP - 5.0, DEP, DEP + GAP):
        assert gap_violation(None, activated, now, GAP, departure=DEP) is None
    v = gap_violation(None, activated, DEP + GAP + 0.5, GAP, departure=DEP)
    assert v is not None and v.kind is ViolationKind.GAP and v.phase == PAD
    assert v.seconds == pytest.approx(GAP + 0.5) and "since the departure" in v.detail
    # a pad report before the departure does not start the clock either
    assert gap_violation(DEP - 15.0, activated, DEP + GAP, GAP, departure=DEP) is None
    # after take-off the gap counts from the last report, in the air
    air = gap_violation(DEP + 30.0, activated, DEP + 30.0 + GAP + 1.0, GAP, departure=DEP)
    assert air is not None and air.phase == AIR


def test_the_first_report_after_a_silent_pad_counts_its_gap_from_the_departure():
    activated = DEP - 20.0
    assert check(nominal([DEP + GAP]), previous=activated).all() == []
    late = check(nominal([DEP + GAP + 2.0]), previous=activated)
    assert kinds(late) == [{ViolationKind.GAP}] and late.all()[0].seconds == pytest.approx(GAP + 2.0)
    # pad reports, then the flight: no gap anywhere
    r = Reports.of(
        np.concatenate([pad(np.arange(DEP - 20.0, DEP, 1.0)).t, np.arange(DEP, DEP + 30.0, 1.0)]),
        np.concatenate([np.full(20, 3.0), 10.0 * np.arange(30.0)]),
        np.concatenate([np.full(20, -4.0), np.zeros(30)]),
        np.full(50, 100.0),
    )
    assert check(r, previous=activated).all() == []


def test_on_the_pad_in_the_grace_conforms_then_not_departed():
    ts = np.arange(DEP, DEP + 20.0, 1.0)
    c = check(pad(ts))
    flagged = [float(t) for t, vs in zip(ts, c.violations, strict=True) if vs]
    assert flagged == [float(t) for t in ts if t > DEP + GRACE]
    assert {v.kind for v in c.all()} == {ViolationKind.NOT_DEPARTED}
    v = c.all()[0]
    assert v.phase == PAD and v.detail.startswith("not departed")
    trs = run_batch(FlightState.ACTIVATED, None, c, ts, SETTINGS.contingent_after_s)
    assert [(t.state, t.time) for t in trs] == [(FlightState.NONCONFORMING, DEP + GRACE + 1.0)]


def test_a_late_take_off_is_caught_by_the_schedule_once_off_the_pad():
    # left the pad 8 s late (in the grace), 80 m behind schedule at DEP + 12
    c = check(Reports.of([DEP + 8.0, DEP + 12.0], [3.0, 40.0], [0.0, 0.0], [100.0, 100.0]))
    assert kinds(c)[0] == set() and ViolationKind.SCHEDULE in kinds(c)[1]
    assert all(v.phase == AIR for v in c.violations[1])


def test_contingent_is_final_and_its_reason_says_what_to_do():
    tr = next_state(FlightState.NONCONFORMING, 10.0, False, 70.0, 60.0)
    assert tr.state is FlightState.CONTINGENT
    reason = reason_for(tr, [], 60.0)
    assert reason is not None and "60.0 s" in reason and CONTINGENT_IS_FINAL in reason
    assert "/end" in CONTINGENT_IS_FINAL and "new intent" in CONTINGENT_IS_FINAL
    # a conforming report does not bring it back
    assert next_state(FlightState.CONTINGENT, 10.0, True, 71.0, 60.0).state is FlightState.CONTINGENT
    back = Transition(FlightState.ACTIVATED, None, True, 80.0)
    assert reason_for(back, [], 60.0) == "conforming again"
    bad = check(pad([DEP - 5.0], dx=40.0, dy=0.0)).all()
    assert reason_for(Transition(FlightState.NONCONFORMING, 1.0, True, 1.0), bad, 60.0) == bad[0].detail
