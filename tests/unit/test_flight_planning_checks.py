"""Parsing a flight plan's area and meeting NFZs (app/services/flight_planning/checks.py), no database."""

from __future__ import annotations

import time

import pytest
from shapely.geometry import Polygon

from app.domain.airspace import Airspace, NoFlyZone
from app.domain.geo import LocalFrame
from app.services.flight_planning.checks import (
    InvalidArea,
    NotSupportedArea,
    airspace_hits,
    parse_area,
    parse_extent,
)

T0 = time.time() + 600


def vol(lo_ref="W84", circle=False, times=True, lo=50.0, hi=100.0):
    v = {
        "altitude_lower": {"value": lo, "reference": lo_ref, "units": "M"},
        "altitude_upper": {"value": hi, "reference": "W84", "units": "M"},
    }
    if circle:
        v["outline_circle"] = {"center": {"lng": -77.0, "lat": 38.9}, "radius": {"value": 100, "units": "M"}}
    else:
        v["outline_polygon"] = {
            "vertices": [
                {"lng": -77.0, "lat": 38.9},
                {"lng": -76.99, "lat": 38.9},
                {"lng": -76.99, "lat": 38.91},
            ]
        }
    d = {"volume": v}
    if times:
        d["time_start"] = {"value": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(T0)), "format": "RFC3339"}
        d["time_end"] = {
            "value": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(T0 + 600)),
            "format": "RFC3339",
        }
    return d


def test_parse_area_counts_vertices_and_circles():
    area = parse_area([vol(), vol(circle=True)])
    assert len(area.volumes) == 2
    assert area.vertices == 3 + 1  # a circle counts one vertex (OPIN0020)
    assert area.volumes[1].polygon_wgs84().area > 0


def test_parse_area_refusals():
    with pytest.raises(NotSupportedArea):
        parse_area([vol(lo_ref="SFC")])
    with pytest.raises(InvalidArea):
        parse_area([vol(times=False)])
    with pytest.raises(InvalidArea):
        parse_area([vol(lo=100.0, hi=100.0)])


def test_extent_may_be_unbounded():
    e = parse_extent(
        {
            "volume": {
                "outline_circle": {"center": {"lng": 0, "lat": 0}, "radius": {"value": 10, "units": "M"}},
                "altitude_lower": {"value": 0, "reference": "SFC", "units": "M"},
            }
        }
    )
    assert e.altitude_lower == float("-inf") and e.time_end == float("inf")


def test_airspace_hits_nfz_in_time_and_altitude():
    frame = LocalFrame(-77.0, 38.9)
    wgs = Polygon([(-76.995, 38.901), (-76.993, 38.901), (-76.993, 38.903), (-76.995, 38.903)])
    local = frame.geometry_to_local(wgs)
    static = NoFlyZone("z1", "static", local, wgs)
    high = NoFlyZone("z2", "high", local, wgs, altitude_lower_m=200.0, altitude_upper_m=300.0)
    later = NoFlyZone("z3", "later", local, wgs, time_start=T0 + 7200, time_end=T0 + 9000)
    bounds_local = frame.geometry_to_local(wgs.buffer(0.1))
    air = Airspace("t", frame, bounds_local, wgs.buffer(0.1), (static, high, later), {})
    area = parse_area([vol()]).volumes
    assert airspace_hits(air, area) == ["static"]
    assert airspace_hits(None, area) == []
