"""Vertiport pads (app.domain.pads): the book's free-pad query, the scheduler's gate, the scenario's
``pads`` / ``movement_s`` and the 30-s scheduler placing take-offs and landings on free pads."""

from __future__ import annotations

import copy
import json

import pytest

from app.domain.airspace import ScenarioError, parse_scenario
from app.domain.pads import ARRIVAL, DEPARTURE, PadBook, PadGate, PadSlot, PadSpec, arrival_interval
from app.domain.planning import NoRoute, Planner, schedule
from tests.conftest import REPO
from tests.unit.planner_helpers import simple_airspace

SPEED = 15.0


def slot(owner: str, start: float, end: float, pad: int = 1, vid: str = "W", movement: str = DEPARTURE):
    return PadSlot(vid, pad, start, end, movement, owner)


def test_free_pad_is_the_lowest_free_one_over_half_open_intervals():
    book = PadBook({"W": PadSpec(2, 60.0)})
    assert book.free_pad("W", 0.0, 60.0) == 1
    book.add([slot("a", 0.0, 60.0)])
    assert book.free_pad("W", 30.0, 90.0) == 2
    assert book.free_pad("W", 60.0, 120.0) == 1  # touching is not overlapping
    book.add([slot("b", 30.0, 90.0, pad=2)])
    assert book.free_pad("W", 50.0, 70.0) is None
    assert book.free_pad("W", 50.0, 70.0, exclude="a") == 1  # a re-plan ignores its own slots
    assert book.free_pad("X", 0.0, 1e9) == 0  # not a vertiport of the book: no pad needed
    book.remove("a")
    assert book.free_pad("W", 0.0, 30.0) == 1
    assert [s.owner for s in book.slots("W", 0.0, 1e9)] == ["b"]


def test_a_long_slot_far_back_still_blocks():
    book = PadBook({"W": PadSpec(1, 60.0)})
    book.add([slot("long", 0.0, 1000.0), slot("short", 1000.0, 1010.0)])
    assert book.free_pad("W", 500.0, 510.0) is None
    assert book.free_pad("W", 1010.0, 1020.0) == 1


def test_assign_names_the_vertiport_and_the_movement():
    book = PadBook({"W": PadSpec(1, 60.0), "E": PadSpec(1, 90.0)})
    got = book.assign("op", "W", "E", 0.0, (300.0, 310.0))
    assert got == [slot("op", 0.0, 60.0), slot("op", 300.0, 400.0, vid="E", movement=ARRIVAL)]
    assert arrival_interval(300.0, 310.0, 90.0) == (300.0, 400.0)
    book.add(got)
    busy = book.assign("other", "W", "E", 60.0, (350.0, 360.0))
    assert isinstance(busy, str) and "vertiport 'E'" in busy and "landing" in busy
    assert isinstance(book.assign("x", "W", None, 30.0, (0.0, 0.0)), str)


def test_the_gate_checks_the_take_off_first_and_the_landing_on_the_route():
    book = PadBook({"W": PadSpec(1, 60.0), "E": PadSpec(1, 60.0)})
    book.add([slot("a", 0.0, 60.0), slot("a", 400.0, 460.0, vid="E", movement=ARRIVAL)])
    gate = PadGate(book, "W", "E")
    assert "vertiport 'W'" in (gate(30.0, None) or "")
    assert gate(60.0, None) is None
    assert "vertiport 'E'" in (gate(60.0, (420.0, 425.0)) or "")
    assert gate(60.0, (460.0, 465.0)) is None
    assert not PadGate(book, None, "X").active and PadGate(book, None, "E").active


def test_the_scheduler_shifts_the_departure_until_both_pads_are_free():
    airspace = simple_airspace()
    planner = Planner(airspace)
    o, d = airspace.vertiports["W"].xy, airspace.vertiports["E"].xy
    book = PadBook({"W": PadSpec(1, 60.0), "E": PadSpec(1, 60.0)})
    book.add([slot("a", 0.0, 75.0)])  # the take-off pad is busy until 75 s: 0, 30, 60 closed
    route = schedule(planner, o, d, 0.0, 300.0, SPEED, gate=PadGate(book, "W", "E"))
    assert route.departure == 90.0
    # a landing booked over the arrival of the 90-s departure pushes it on by whole steps
    band = (float(route.eta_early[-1]), float(route.eta_late[-1]))
    book.add([slot("b", band[0] - 10.0, band[1] + 40.0, vid="E", movement=ARRIVAL)])
    later = schedule(planner, o, d, 0.0, 300.0, SPEED, gate=PadGate(book, "W", "E"))
    assert later.departure > 90.0 and later.eta_early[-1] >= band[1] + 40.0
    book.add([slot("c", 0.0, 1000.0)])
    with pytest.raises(NoRoute) as info:
        schedule(planner, o, d, 0.0, 300.0, SPEED, gate=PadGate(book, "W", "E"))
    assert "no free pad at vertiport 'W'" in info.value.reason


def _dc() -> dict:
    return json.loads((REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson").read_text())


def _with(doc: dict, **props: object) -> dict:
    doc = copy.deepcopy(doc)
    for f in doc["features"]:
        if f["properties"]["kind"] == "vertiport" and str(f["properties"]["id"]) == "3":
            f["properties"].update(props)
    return doc


def test_scenario_pads_default_to_one_and_round_trip():
    doc = _dc()
    airspace = parse_scenario(_with(doc, pads=3, movement_s=45))
    v = airspace.vertiport("3")
    assert (v.pads, v.movement_s) == (3, 45.0)
    assert (airspace.vertiport("0").pads, airspace.vertiport("0").movement_s) == (1, None)
    again = parse_scenario(airspace.to_geojson()).vertiport("3")
    assert (again.pads, again.movement_s) == (3, 45.0)


@pytest.mark.parametrize(
    "props",
    [
        {"pads": 0},
        {"pads": -1},
        {"pads": 2.5},
        {"pads": "2"},
        {"pads": False},
        {"pads": 10**6},
        {"movement_s": 0},
        {"movement_s": float("nan")},
        {"movement_s": "90"},
        {"movement_s": 1e9},
    ],
)
def test_bad_pads_are_reported_with_the_vertiport(props):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_with(_dc(), **props))
    key = next(iter(props))
    assert any(p.startswith(f"vertiport '3': {key} must be") for p in info.value.problems), (
        info.value.problems
    )
