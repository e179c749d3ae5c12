"""The independent flight verification on a tiny hand-made case, flown in real BlueSky.

Three straight contracts near Washington: A (west -> east) and B (south -> north) cross at the same
time, each with honest volumes; C flies far to the north through an NFZ and its published volumes are
two minutes late. Expected: only C has samples outside its own OV, (A, B) is the one intersecting pair
and gives the minimum separation, only C incurs into the NFZ, and one of three was re-planned.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest

from app.verification.flights import FlightModel, Snapshot, verify

pytestmark = pytest.mark.bluesky

LON0, LAT0 = -77.0, 38.9
M_LAT = 111_320.0
M_LON = M_LAT * math.cos(math.radians(LAT0))
DEPART = 1_700_000_000.0  # a fixed instant (2023-11-14), not tied to today
SPEED = 15.0


def ll(x: float, y: float) -> list[float]:
    """Local metres east/north of (LON0, LAT0) -> [lon, lat]."""
    return [LON0 + x / M_LON, LAT0 + y / M_LAT]


def rfc(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat().replace("+00:00", "Z")


def straight(a: tuple[float, float], b: tuple[float, float], late_s: float = 0.0) -> list[dict]:
    """60-s volumes along a->b at SPEED: the stretch flown in the window +- 100 m, +- 60 m wide."""
    (ax, ay), (bx, by) = a, b
    length = math.hypot(bx - ax, by - ay)
    ux, uy = (bx - ax) / length, (by - ay) / length
    vols = []
    for k in range(math.ceil(length / SPEED / 60.0) + 1):
        s0, s1 = SPEED * 60 * k - 100, min(length + 100, SPEED * 60 * (k + 1) + 100)
        corners = [(s0, -60), (s1, -60), (s1, 60), (s0, 60)]
        ring = [ll(ax + s * ux - w * uy, ay + s * uy + w * ux) for s, w in corners]
        t0 = DEPART + 60 * k + late_s
        vols.append(
            {
                "volume": {
                    "outline_polygon": {"vertices": [{"lng": p[0], "lat": p[1]} for p in ring]},
                    "altitude_lower": {"value": 60.0, "reference": "W84", "units": "M"},
                    "altitude_upper": {"value": 120.0, "reference": "W84", "units": "M"},
                },
                "time_start": {"value": rfc(t0), "format": "RFC3339"},
                "time_end": {"value": rfc(t0 + 60), "format": "RFC3339"},
            }
        )
    return vols


def operation(op_id: str, a: tuple[float, float], b: tuple[float, float], replans: int) -> dict:
    return {
        "id": op_id,
        "state": "Accepted",
        "route": {"type": "LineString", "coordinates": [ll(*a), ll(*b)]},
        "departure": rfc(DEPART),
        "cruise_speed_mps": SPEED,
        "altitude_lower_m": 60.0,
        "altitude_upper_m": 120.0,
        "replans": replans,
    }


def square(cx: float, cy: float, half: float) -> list[list[float]]:
    ring = [
        ll(cx - half, cy - half),
        ll(cx + half, cy - half),
        ll(cx + half, cy + half),
        ll(cx - half, cy + half),
    ]
    return [[*ring, ring[0]]]


@pytest.fixture(scope="module")
def report():
    legs = {"A": ((-1500, 0), (1500, 0)), "B": ((0, -1500), (0, 1500)), "C": ((-1500, 6000), (1500, 6000))}
    airspace = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {"kind": "operational_bounds"},
                "geometry": {"type": "Polygon", "coordinates": square(0, 2500, 5000)},
            },
            {
                "type": "Feature",
                "properties": {"kind": "nfz", "id": "nfz-0"},
                "geometry": {"type": "Polygon", "coordinates": square(0, 6000, 200)},
            },
        ],
    }
    snap = Snapshot(
        airspace=airspace,
        constraints=[],
        operations=[
            operation("A", *legs["A"], replans=0),
            operation("B", *legs["B"], replans=0),
            operation("C", *legs["C"], replans=1),
            {**operation("D", *legs["A"], replans=0), "state": "Rejected"},
        ],
        volumes={"A": straight(*legs["A"]), "B": straight(*legs["B"]), "C": straight(*legs["C"], late_s=120)},
    )
    return verify(snap, FlightModel(aircraft_per_contract=3, seed=1))


def test_every_aircraft_flew_and_was_sampled(report):
    assert report.contracts == 3 and report.aircraft == 9
    assert report.unfinished_aircraft == 0
    # 3 km at about 15 m/s: about 200 samples per aircraft
    assert 9 * 170 < report.samples < 9 * 240


def test_only_the_late_contract_leaves_its_volumes(report):
    assert set(report.outside_by_contract) == {"C"}
    assert report.outside_by_contract["C"] > 100
    assert report.samples_outside_own_ov == report.outside_by_contract["C"]
    assert report.inside_share < 1.0


def test_crossing_contracts_are_the_intersecting_pair(report):
    assert report.intersecting_pairs == [("A", "B")]
    assert report.intersecting_contract_pairs == 1 and report.intersecting_volume_pairs >= 1


def test_nfz_incursions_are_counted_for_the_route_through_it(report):
    assert report.routes_crossing_nfz == 1
    # 400 m of NFZ at 15 m/s by 3 aircraft: about 80 samples
    assert 50 < report.nfz_incursion_samples < 110


def test_minimum_separation_is_at_the_crossing(report):
    assert report.min_horizontal_separation_m is not None
    assert report.min_horizontal_separation_m < 40.0
    assert sorted(report.min_separation_at["operations"]) == ["A", "B"]
    assert abs(report.min_separation_at["t"] - (DEPART + 100)) < 15


def test_one_shot_rate_comes_from_the_operation_records(report):
    assert (report.accepted, report.accepted_first_contract, report.rejected) == (3, 2, 1)
    assert report.one_shot_rate == pytest.approx(2 / 3)
    assert np.isfinite(report.seconds["fly"])
