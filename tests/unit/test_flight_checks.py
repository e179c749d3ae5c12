"""The verification's counting functions on hand-made samples (no BlueSky): conformance, NFZ, separation."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest

from app.verification.flights import (
    ContractFlight,
    Samples,
    Snapshot,
    contract_volumes,
    first_contract_share,
    min_horizontal_separation,
    nfz_incursions,
    one_shot,
    plane_for,
    progress_m,
    samples_outside_own_ov,
)

LON0, LAT0 = -77.0, 38.9
KX = 111_320.0 * math.cos(math.radians(LAT0))
T0 = 1_700_000_000.0  # a fixed instant (2023-11-14): these checks never compare with now


def ll(x: float, y: float) -> list[float]:
    return [LON0 + x / KX, LAT0 + y / 111_320.0]


def square(cx: float, cy: float, h: float) -> list[list[float]]:
    ring = [ll(cx - h, cy - h), ll(cx + h, cy - h), ll(cx + h, cy + h), ll(cx - h, cy + h)]
    return [*ring, ring[0]]


def iso(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat().replace("+00:00", "Z")


def contract_fc(cx: float, cy: float, h: float, t0: float, t1: float, z0=60.0, z1=120.0) -> dict:
    """A GET /operations/{id}/contract body with one square OV."""
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": {"type": "Polygon", "coordinates": [square(cx, cy, h)]},
                "properties": {
                    "time_start": iso(t0),
                    "time_end": iso(t1),
                    "altitude_lower_m": z0,
                    "altitude_upper_m": z1,
                },
            }
        ],
    }


AIRSPACE = {
    "type": "FeatureCollection",
    "features": [
        {
            "type": "Feature",
            "properties": {"kind": "operational_bounds"},
            "geometry": {"type": "Polygon", "coordinates": [square(0, 0, 3000)]},
        },
        {
            "type": "Feature",
            "properties": {"kind": "nfz", "id": "n"},
            "geometry": {"type": "Polygon", "coordinates": [square(1000, 0, 100)]},
        },
    ],
}


def flight(op_id: str, vols: list[dict]) -> ContractFlight:
    return ContractFlight(op_id, np.array([ll(0, 0), ll(500, 0)]), T0, 15.0, 90.0, vols)


def samples(rows: list[tuple[int, float, float, float, float]]) -> Samples:
    """rows: (contract, t offset s, x m, y m, alt m)."""
    a = np.array(rows, dtype=float)
    lonlat = np.array([ll(x, y) for x, y in a[:, 2:4]])
    return Samples(
        contract=a[:, 0].astype(np.int64),
        aircraft=np.arange(len(a)),
        t=T0 + a[:, 1],
        lon=lonlat[:, 0],
        lat=lonlat[:, 1],
        alt=a[:, 4],
    )


@pytest.fixture
def plane():
    return plane_for(AIRSPACE)


def test_conformance_counts_time_altitude_and_footprint_misses(plane):
    flights = [flight("A", contract_volumes(contract_fc(0, 0, 50, T0, T0 + 60)))]
    s = samples(
        [
            (0, 10, 0, 0, 90),  # inside
            (0, 60, 49, -49, 60),  # on the edges of time, footprint and altitude: inside
            (0, 70, 0, 0, 90),  # no valid OV at t
            (0, 20, 0, 0, 130),  # altitude out of band
            (0, 30, 60, 0, 90),  # 10 m outside the footprint
        ]
    )
    n, by, diag = samples_outside_own_ov(s, flights, plane)
    assert n == 3 and by == {"A": 3}
    assert (diag["no_valid_ov"], diag["altitude"], diag["footprint"]) == (1, 1, 1)
    assert diag["footprint_gap_m"]["max"] == pytest.approx(10.0, abs=0.5)


def test_only_own_contract_volumes_count(plane):
    flights = [
        flight("A", contract_volumes(contract_fc(0, 0, 50, T0, T0 + 60))),
        flight("B", contract_volumes(contract_fc(1000, 1000, 50, T0, T0 + 60))),
    ]
    s = samples([(1, 10, 0, 0, 90), (0, 10, 0, 0, 90)])  # B's aircraft inside A's OV only
    n, by, _ = samples_outside_own_ov(s, flights, plane)
    assert n == 1 and by == {"B": 1}


def test_nfz_samples_and_routes_crossing(plane):
    through = ContractFlight("C", np.array([ll(800, 0), ll(1200, 0)]), T0, 15.0, 90.0, [])
    beside = ContractFlight("D", np.array([ll(800, 500), ll(1200, 500)]), T0, 15.0, 90.0, [])
    s = samples([(0, 10, 1000, 0, 90), (0, 11, 1050, 50, 90), (1, 10, 1000, 500, 90), (0, 12, 1150, 0, 90)])
    snap = Snapshot(AIRSPACE, [], [], {})
    assert nfz_incursions(s, [through, beside], snap, plane) == (2, 1)


def test_active_constraints_count_only_in_their_window(plane):
    cons = [
        {
            "geometry": {"type": "Polygon", "coordinates": [square(-1000, 0, 100)]},
            "properties": {"time_start": iso(T0 + 100), "time_end": iso(T0 + 200)},
        }
    ]
    f = flight("A", [])
    s = samples([(0, 50, -1000, 0, 90), (0, 150, -1000, 0, 90)])
    assert nfz_incursions(s, [f], Snapshot(AIRSPACE, cons, [], {}), plane)[0] == 1


def test_min_separation_is_between_different_contracts_at_the_same_time(plane):
    flights = [flight("A", []), flight("B", [])]
    s = samples(
        [
            (0, 10, 0, 0, 90),
            (0, 10, 3, 0, 90),  # same contract, 3 m: ignored
            (1, 10, 0, 40, 90),  # 40 m from A's first
            (1, 11, 0, 1, 90),  # 1 m from A's position at t=10, but a second later: ignored
        ]
    )
    d, at = min_horizontal_separation(s, flights, plane, per_contract=2)
    assert d == pytest.approx(40.0, abs=0.5)
    assert sorted(at["operations"]) == ["A", "B"] and at["t"] == T0 + 10


def test_one_shot_rate_from_operation_records():
    ops = [
        {"state": "Accepted", "replans": 0},
        {"state": "Accepted", "replans": 2},
        {"state": "Accepted", "replans": 0},
        {"state": "Rejected", "replans": 3},
        {"state": "Cancelled", "replans": 0},
    ]
    assert one_shot(ops) == (3, 2, pytest.approx(2 / 3), 1)
    assert one_shot([]) == (0, 0, None, 0)


def test_first_contract_share_counts_contract_stage_rejections_only():
    route = {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}
    ops = [
        {"state": "Accepted", "replans": 0, "route": route},
        {"state": "Accepted", "replans": 1, "route": route},
        {"state": "Rejected", "replans": 3, "route": route},  # conflicts after re-plans: counted
        {"state": "Rejected", "replans": 0, "route": None},  # no route at planning: not counted
        {"state": "Planned", "replans": 0, "route": route},
    ]
    assert first_contract_share(ops) == (3, pytest.approx(1 / 3))


def test_schedule_progress_is_the_true_position_on_the_flying_leg() -> None:
    route = np.array([[0.0, 0.0], [1000.0, 0.0], [1000.0, 1000.0], [0.0, 1000.0]])
    assert progress_m(route, 0, 400.0, 3.0) == pytest.approx(400.0)
    assert progress_m(route, 0, -20.0, 0.0) == pytest.approx(-20.0)  # behind the origin: negative
    # cutting the first corner (already flying leg 1): the nearer of legs 0 and 1 counts
    assert progress_m(route, 1, 995.0, 2.0) == pytest.approx(995.0)
    assert progress_m(route, 1, 998.0, 30.0) == pytest.approx(1030.0)
    # the last leg is not clipped beyond the destination; a far leg is never used
    assert progress_m(route, 2, -10.0, 1000.0) == pytest.approx(3010.0)
    assert progress_m(route, 2, 500.0, 1001.0) == pytest.approx(2500.0)


def test_uniform_spread_fleet_draws_the_monte_carlos_spread() -> None:
    import math

    import numpy as np

    from app.verification.flights import ContractFlight, FlightModel, VerificationError, fleet_plan

    wp = np.array([[-77.03, 38.88], [-77.0, 38.88]])
    flight = ContractFlight("op", wp, 1.8e9, 15.0, 100.0, [])
    model = FlightModel(aircraft_per_contract=400, spread="uniform", speed_spread_mps=1.0, seed=3)
    plan = fleet_plan([flight], model)
    speeds = np.array([a["speeds"] for a in plan["aircraft"]])
    assert np.all(speeds == speeds[:, :1])  # one speed per aircraft for the whole flight
    assert 14.0 <= speeds.min() < 14.05 and 15.95 < speeds.max() <= 16.0
    coslat = math.cos(math.radians(38.88))
    dx = np.array([(a["lon"] - wp[0, 0]) * 111_320.0 * coslat for a in plan["aircraft"]])
    dy = np.array([(a["lat"] - wp[0, 1]) * 111_320.0 for a in plan["aircraft"]])
    r = np.hypot(dx, dy)
    assert r.max() <= 30.0 + 1.0 and np.mean(r < 15.0) < 0.4  # uniform in the disc (1/4 inside r/2)
    assert "schedule keeping" in model.describe() and "U(-1, +1)" in model.describe()
    free = FlightModel(schedule_tau_s=None)
    assert "without schedule keeping" in free.describe()
    with pytest.raises(VerificationError):
        FlightModel(spread="triangular")


def test_each_verification_aircraft_banks_for_its_contracts_stated_turn_radius() -> None:
    from app.verification.flights import FlightModel, bank_rad, fleet_plan, flights_of

    assert bank_rad(30.0, None) == pytest.approx(math.radians(25.0))  # no radius stated: BlueSky's bank
    assert bank_rad(10.0, 45.0) == pytest.approx(math.radians(25.0))  # slow: 25 deg already turns tighter
    fast = bank_rad(33.0, 45.0)
    assert 33.0**2 / (9.80665 * math.tan(fast)) == pytest.approx(45.0)  # exactly the stated radius
    wp = np.array([[-77.03, 38.88], [-77.0, 38.88]])
    arcs = ContractFlight("arcs", wp, 1.8e9, 30.0, 100.0, [], turn_radius_m=45.0)
    older = ContractFlight("older", wp, 1.8e9, 30.0, 100.0, [])
    model = FlightModel(aircraft_per_contract=50, spread="uniform", speed_spread_mps=1.0, seed=3)
    plan = fleet_plan([arcs, older], model)
    for a in plan["aircraft"]:
        v = a["speeds"][0] + model.schedule_max_mps  # its fastest commanded speed
        radius = v * v / (9.80665 * math.tan(a["bank_rad"]))
        assert radius == pytest.approx(45.0) if a["contract"] == 0 else radius > 150.0
    op = {
        "id": "a",
        "state": "Accepted",
        "route": {"type": "LineString", "coordinates": wp.tolist()},
        "departure": iso(T0),
        "cruise_speed_mps": 30.0,
        "altitude_lower_m": 80.0,
        "altitude_upper_m": 100.0,
        "flight_model": {"turn_radius_m": 45.0},
    }
    old = {**op, "id": "b", "flight_model": {"window_s": 10.0}}  # stored before turn_radius_m existed
    snap = Snapshot(airspace={}, constraints=[], operations=[op, old], volumes={"a": [], "b": []})
    assert [f.turn_radius_m for f in flights_of(snap)] == [45.0, None]
