"""The flying client's false alarms come from the event history (app/cli/fly_summary.py)."""

from __future__ import annotations

from app.adapters.live_flight import Deviation
from app.cli.fly_summary import Flight, Summary, Traffic, alarms_of

DEP = 1000.0


def state(frm: str, to: str, reason: str = "r") -> dict:
    return {"kind": "state", "payload": {"from": frm, "to": to, "reason": reason}}


def conformance(t: float, phase: str, kind: str = "gap") -> dict:
    return {"kind": "conformance", "payload": {"violations": [{"kind": kind, "time": t, "phase": phase}]}}


def test_each_change_from_activated_is_an_alarm_with_its_first_violation():
    events = [
        state("Accepted", "Activated"),
        state("Activated", "Nonconforming", "no report for 11.0 s"),  # the janitor's, on the pad
        conformance(990.0, "pad"),
        {"kind": "off_nominal", "payload": {}},
        state("Nonconforming", "Activated"),
        state("Activated", "Nonconforming"),
        conformance(1050.0, "air", "outside_volume"),
        state("Nonconforming", "Contingent"),  # not from Activated: the same alarm going on
        state("Contingent", "Ended"),
    ]
    alarms = alarms_of(events, DEP)
    assert [(a.to, a.time, a.phase) for a in alarms] == [
        ("Nonconforming", 990.0, "pad"),
        ("Nonconforming", 1050.0, "air"),
    ]
    assert alarms[0].reason == "no report for 11.0 s"
    # without a phase (an older service): before the departure is the pad
    old = [
        state("Activated", "Nonconforming"),
        {"kind": "conformance", "payload": {"violations": [{"time": 995.0}]}},
    ]
    assert alarms_of(old, DEP)[0].phase == "pad"


def test_false_alarms_are_those_of_nominal_flights_and_before_a_deviation_by_phase():
    events = [state("Activated", "Nonconforming"), conformance(990.0, "pad")]
    late = [state("Activated", "Nonconforming"), conformance(1045.0, "air", "outside_volume")]
    nominal = Flight("a", "o", DEP, "Ended", alarms=alarms_of(events, DEP))
    deviated = Flight("b", "o", DEP, "Ended", Deviation("lateral", 40.0, 80.0), alarms=alarms_of(late, DEP))
    early = Flight("c", "o", DEP, "Ended", Deviation("lateral", 40.0, 80.0), alarms=alarms_of(events, DEP))
    out = Summary([nominal, deviated, early], Traffic()).to_dict()
    assert (out["false_alarms"], out["false_alarms_pad"], out["false_alarms_air"]) == (2, 2, 0)
    assert out["nonconforming_events_nominal"] == 1
