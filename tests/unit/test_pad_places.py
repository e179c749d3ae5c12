"""Spread pads: a vertiport's pads at their own places (``pad_spacing_m``, ``pad_columns``), validated
like vertiports, and flights that take off from and land on the place of a free pad, so that a
vertiport handles several movements at once in space as well as in the book."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from app.domain.airspace import ScenarioError, parse_scenario
from app.domain.occupancy import OccupancyIndex
from app.domain.pads import DEPARTURE, PadBook, PadChooser, PadGate, PadSpec, pad_layout
from app.domain.planning import Planner, PlannerParams, schedule
from app.domain.planning.route import EtaBand
from tests.unit.planner_helpers import scenario

SPEED = 15.0
PARAMS = PlannerParams(separation_m=54.0, window_s=10.0, window_margin_s=2.0, arrival_tail_s=5.0)


def _spread_doc(spacing: float = 150.0, columns: int | None = None, nfzs: list | None = None) -> dict:
    doc = scenario(box(-2500, -2500, 2500, 2500), nfzs or [], {"W": (-1500.0, 0.0), "E": (1500.0, 0.0)})
    for f in doc["features"]:
        if f["properties"]["kind"] == "vertiport":
            f["properties"].update(pads=4, pad_spacing_m=spacing)
            if columns is not None:
                f["properties"]["pad_columns"] = columns
    return doc


def test_layout_is_a_centred_grid_of_the_spacing():
    square = np.array(pad_layout((100.0, 50.0), 16, 120.0))
    assert square.mean(axis=0).tolist() == [100.0, 50.0]
    gaps = [math.dist(a, b) for i, a in enumerate(square) for b in square[i + 1 :]]
    assert min(gaps) == 120.0 and np.ptp(square[:, 0]) == np.ptp(square[:, 1]) == 360.0  # 4 x 4
    rows = np.array(pad_layout((0.0, 0.0), 16, 120.0, columns=8))
    assert np.ptp(rows[:, 0]) == 840.0 and np.ptp(rows[:, 1]) == 120.0  # 2 x 8, east-west
    assert set(pad_layout((3.0, 4.0), 5, 0.0)) == {(3.0, 4.0)}  # no spacing: every pad at the point


def test_scenario_places_round_trip_and_a_pad_in_an_nfz_is_named():
    air = parse_scenario(_spread_doc(columns=2))
    w = air.vertiports["W"]
    assert (w.pad_spacing_m, w.pad_columns) == (150.0, 2) and len(set(w.pad_positions)) == 4
    again = parse_scenario(air.to_geojson())
    assert again.vertiports["W"].pad_positions == w.pad_positions
    tower = [("tower", box(1560, 60, 1600, 100), {})]  # 85 m from E's point, on the place of its pad 4
    parse_scenario(_spread_doc(spacing=0.0, nfzs=tower))  # every pad at the point: valid
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_spread_doc(nfzs=tower))
    assert info.value.problems == ["vertiport 'E' pad 4: inside no-fly zone 'tower'"]
    wrong = _spread_doc()
    wrong["features"][1]["properties"]["pad_spacing_m"] = -1
    with pytest.raises(ScenarioError, match="pad_spacing_m must be a number of metres"):
        parse_scenario(wrong)


def _setup():
    air = parse_scenario(_spread_doc())
    planner = Planner(air, PARAMS)
    specs = {v.id: PadSpec(v.pads, 60.0, v.pad_positions) for v in air.vertiports.values()}
    return air, planner, PadBook(specs)


def _plan(air, planner, book, occupancy, dep):
    w, e = air.vertiports["W"], air.vertiports["E"]

    band = EtaBand(SPEED, PARAMS.speed_uncertainty_mps, PARAMS.along_track_tolerance_m)

    def eta(origin):
        length = planner.shortest_length(origin, e.xy)
        return float(band.earliest(length)), float(band.latest(length))

    chooser = PadChooser(book, "W", "E", (w.xy, e.xy), planner.place_test(occupancy, None), eta, 12.0)
    return schedule(
        planner, w.xy, e.xy, dep, dep + 300.0, SPEED, occupancy=occupancy,
        gate=PadGate(book, "W", "E"), endpoints=chooser,
    )  # fmt: skip


def test_simultaneous_departures_take_different_pads_and_keep_the_separation():
    air, planner, book = _setup()
    occupancy = OccupancyIndex(bin_s=60.0)
    routes = []
    for k in range(3):  # three flights W -> E, all asking for the same departure
        route = _plan(air, planner, book, occupancy, 1000.0)
        ends = (tuple(route.waypoints[0]), tuple(route.waypoints[-1]))
        band = (float(route.eta_early[-1]), float(route.eta_late[-1]))
        slots = book.assign(f"op{k}", "W", "E", route.departure, band, None, ends)
        assert not isinstance(slots, str)
        book.add(slots)
        occupancy.add(f"op{k}", planner.corridor(f"op{k}", route, None))
        routes.append((route, slots))
    pads_w = air.vertiports["W"].pad_positions
    assert [r.departure for r, _ in routes][:2] == [1000.0, 1000.0]  # the second took another pad
    starts = [tuple(r.waypoints[0]) for r, _ in routes]
    assert len(set(starts)) == 3 and all(s in pads_w for s in starts)
    for route, slots in routes:  # each holds the pad at its own end points
        take_off = next(s for s in slots if s.movement == DEPARTURE)
        assert pads_w[take_off.pad - 1] == tuple(route.waypoints[0])
    corridors = [planner.corridor(f"op{k}", r, None) for k, (r, _) in enumerate(routes)]
    for i, a in enumerate(corridors):  # independent check: no two corridors overlap in space and time
        for b in corridors[i + 1 :]:
            for pa in a:
                for pb in b:
                    if pa.time_start <= pb.time_end and pb.time_start <= pa.time_end:
                        assert pa.footprint.intersection(pb.footprint).area < 1e-6
    with_one_point = _single_point_departures()
    assert with_one_point[1] > 1000.0  # the same flights from one point: the second must wait


def _single_point_departures() -> list[float]:
    air = parse_scenario(_spread_doc(spacing=0.0))
    planner = Planner(air, PARAMS)
    book = PadBook({v.id: PadSpec(v.pads, 60.0, v.pad_positions) for v in air.vertiports.values()})
    occupancy = OccupancyIndex(bin_s=60.0)
    out = []
    for k in range(2):
        route = _plan(air, planner, book, occupancy, 1000.0)
        occupancy.add(f"op{k}", planner.corridor(f"op{k}", route, None))
        band = (float(route.eta_early[-1]), float(route.eta_late[-1]))
        book.add(book.assign(f"op{k}", "W", "E", route.departure, band))  # type: ignore[arg-type]
        out.append(route.departure)
    return out


def test_a_pad_booked_or_occupied_is_skipped_and_the_gate_checks_the_routes_own_pad():
    air, planner, book = _setup()
    w = air.vertiports["W"]
    occupancy = OccupancyIndex(bin_s=60.0)
    from shapely.geometry import Point

    from app.domain.occupancy import Obstacle4D

    p1, p2, p3, p4 = w.pad_positions  # 2 x 2: 1 and 2 south, 2 and 4 east (nearer E)
    occupancy.add("parked", [Obstacle4D("parked", Point(p1).buffer(5.0), 900.0, 1100.0)])  # on pad 1
    book.add(book.assign("booked", "W", None, 990.0, (0.0, 0.0), None, (p2, p2)))  # type: ignore[arg-type]
    route = _plan(air, planner, book, occupancy, 1000.0)
    assert tuple(route.waypoints[0]) == p4 and route.departure == 1000.0  # of 3 and 4, the nearer E
    occupancy.add("parked too", [Obstacle4D("parked too", Point(p4).buffer(5.0), 900.0, 1100.0)])
    route = _plan(air, planner, book, occupancy, 1000.0)
    assert tuple(route.waypoints[0]) == p3 and route.departure == 1000.0
    gate = PadGate(book, "W", "E")
    assert gate(1000.0, None, (p2, route.waypoints[-1])) is not None  # pad 2 is booked then
    assert "pad 2 booked" in (gate(1000.0, None, (p2, route.waypoints[-1])) or "")
    assert gate(1000.0, None, (p3, route.waypoints[-1])) is None
