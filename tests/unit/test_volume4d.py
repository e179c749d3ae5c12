"""Volume4D: F3548 mapping (parsed by uas_standards' own types) and layered 4D intersection."""

from __future__ import annotations

import math

import pytest
from implicitdict import ImplicitDict
from pyproj import Geod
from shapely.geometry import Point, box
from uas_standards.astm.f3548.v21.api import Volume4D as F3548Volume4D

from app.domain.geo import LocalFrame
from app.domain.volume4d import (
    Volume4D,
    Volume4DError,
    f3548_time,
    from_f3548,
    from_operational_volume,
    parse_rfc3339,
)
from app.domain.volumes import OperationalVolume

FRAME = LocalFrame(-77.03, 38.90)
T0 = 1_736_928_000.0  # 2025-01-15T08:00:00Z (a fixed instant for formatting, not a departure)


def ov(x0: float, y0: float, x1: float, y1: float, t0: float = T0, t1: float = T0 + 60, lo=100.0, hi=150.0):
    return OperationalVolume(
        time_start=t0, time_end=t1, footprint=box(x0, y0, x1, y1), altitude_lower_m=lo, altitude_upper_m=hi
    )


def test_from_operational_volume_maps_local_metres_to_wgs84_open_ring():
    v = from_operational_volume(ov(0, 0, 1000, 500), FRAME)
    assert len(v.outline) == 4  # shapely's closing vertex dropped
    assert v.outline[0] != v.outline[-1]
    # the box corners, back in local metres, are where they were (sub-millimetre)
    back = v.footprint_local(FRAME)
    assert back.symmetric_difference(box(0, 0, 1000, 500)).area < 1e-3
    assert (v.altitude_lower, v.altitude_upper, v.time_start, v.time_end) == (100.0, 150.0, T0, T0 + 60)
    lon, lat = v.outline[0]
    assert -77.1 < lon < -76.9 and 38.8 < lat < 39.0


def test_to_f3548_is_parsed_by_the_standard_types_with_exact_field_values():
    v = from_operational_volume(ov(0, 0, 1000, 500, t0=T0 + 0.25, t1=T0 + 60.0004), FRAME)
    d = v.to_f3548()
    parsed = ImplicitDict.parse(d, F3548Volume4D)
    assert parsed.volume.altitude_lower.reference == "W84" and parsed.volume.altitude_lower.units == "M"
    assert parsed.volume.altitude_upper.value == 150.0
    assert parsed.time_start.format == "RFC3339"
    assert d["time_start"]["value"] == "2025-01-15T08:00:00.250Z"
    # rounded outward: the end 0.4 ms past the second becomes the next millisecond
    assert d["time_end"]["value"] == "2025-01-15T08:01:00.001Z"
    assert parsed.time_end.value.datetime.timestamp() >= v.time_end
    assert len(parsed.volume.outline_polygon.vertices) == 4
    assert "outline_circle" not in d["volume"]
    assert set(d) == {"volume", "time_start", "time_end"}


def test_round_trip_through_f3548_dict():
    v = from_operational_volume(ov(-300, -200, 400, 900, t0=T0 + 0.5, t1=T0 + 90.5), FRAME)
    w = from_f3548(v.to_f3548())
    assert w.outline == v.outline
    assert w.time_start == pytest.approx(v.time_start, abs=1e-3)
    assert w.time_end == pytest.approx(v.time_end, abs=1e-3)
    assert (w.altitude_lower, w.altitude_upper) == (v.altitude_lower, v.altitude_upper)


def test_from_f3548_accepts_a_dict_serialised_from_the_standard_types():
    std = ImplicitDict.parse(
        {
            "volume": {
                "outline_polygon": {
                    "vertices": [
                        {"lng": -77.0, "lat": 38.9},
                        {"lng": -76.99, "lat": 38.9},
                        {"lng": -77.0, "lat": 38.91},
                    ]
                },
                "altitude_lower": {"value": 10, "reference": "W84", "units": "M"},
                "altitude_upper": {"value": 60.5, "reference": "W84", "units": "M"},
            },
            "time_start": {"value": "2025-01-15T10:00:00+01:00", "format": "RFC3339"},
            "time_end": {"value": "2025-01-15T09:30:00Z", "format": "RFC3339"},
        },
        F3548Volume4D,
    )
    v = from_f3548(dict(std))
    assert v.time_start == parse_rfc3339("2025-01-15T09:00:00Z")
    assert v.time_end - v.time_start == 1800.0
    assert v.altitude_upper == 60.5
    assert v.is_bounded


def test_unbounded_area_of_interest_round_trips_without_the_missing_fields():
    v = Volume4D(outline=((0.0, 0.0), (0.01, 0.0), (0.0, 0.01)))
    assert not v.is_bounded
    d = v.to_f3548()
    assert set(d) == {"volume"} and set(d["volume"]) == {"outline_polygon"}
    ImplicitDict.parse(d, F3548Volume4D)
    w = from_f3548(d)
    assert w.time_start == -math.inf and w.altitude_upper == math.inf


def test_outline_circle_becomes_a_polygon_containing_the_circle():
    d = {
        "volume": {
            "outline_circle": {
                "center": {"lng": -77.0, "lat": 38.9},
                "radius": {"value": 500.0, "units": "M"},
            },
            "altitude_lower": {"value": 0, "reference": "W84", "units": "M"},
            "altitude_upper": {"value": 120, "reference": "W84", "units": "M"},
        },
        "time_start": {"value": "2025-01-15T10:00:00Z", "format": "RFC3339"},
        "time_end": {"value": "2025-01-15T10:10:00Z", "format": "RFC3339"},
    }
    ImplicitDict.parse(d, F3548Volume4D)
    v = from_f3548(d)
    frame = LocalFrame(-77.0, 38.9)
    poly = v.footprint_local(frame)
    geod = Geod(ellps="WGS84")
    for az in range(0, 360, 7):
        lon, lat, _ = geod.fwd(-77.0, 38.9, az, 499.9)
        assert poly.contains(Point(frame.point_to_local(lon, lat)))
    assert poly.area < math.pi * 520**2


@pytest.mark.parametrize(
    ("mutate", "needle"),
    [
        (lambda d: d.pop("volume"), "volume"),
        (lambda d: d["volume"]["altitude_lower"].update(reference="SFC"), "reference"),
        (lambda d: d["volume"]["altitude_upper"].update(units="FT"), "units"),
        (lambda d: d["time_start"].update(value="2025-01-15T10:00:00"), "time zone"),
        (lambda d: d["time_end"].update(value="tomorrow"), "RFC 3339"),
        (lambda d: d["time_end"].update(format="unix"), "format"),
        (lambda d: d["volume"]["outline_polygon"]["vertices"].pop(), "at least 3"),
        (lambda d: d["volume"]["outline_polygon"]["vertices"][0].update(lat=91.0), "out of range"),
        (lambda d: d["volume"]["outline_polygon"]["vertices"][0].update(lng="x"), "lng"),
        (lambda d: d["volume"].update(outline_circle={"center": {}, "radius": {}}), "exactly one"),
        (lambda d: d["volume"]["altitude_lower"].update(value=1e9), "above altitude_upper"),
        (lambda d: d["volume"]["altitude_lower"].update(value=float("nan")), "finite"),
    ],
)
def test_malformed_f3548_dicts_raise_a_named_error(mutate, needle):
    d = from_operational_volume(ov(0, 0, 100, 100), FRAME).to_f3548()
    d["volume"]["outline_polygon"]["vertices"] = d["volume"]["outline_polygon"]["vertices"][:3]
    mutate(d)
    with pytest.raises(Volume4DError, match=needle):
        from_f3548(d)


def test_closing_and_duplicate_vertices_are_dropped():
    d = {
        "volume": {
            "outline_polygon": {
                "vertices": [
                    {"lng": 0.0, "lat": 0.0},
                    {"lng": 0.01, "lat": 0.0},
                    {"lng": 0.01, "lat": 0.0},
                    {"lng": 0.0, "lat": 0.01},
                    {"lng": 0.0, "lat": 0.0},
                ]
            }
        }
    }
    assert from_f3548(d).outline == ((0.0, 0.0), (0.01, 0.0), (0.0, 0.01))


def vol(x0, y0, x1, y1, **kw) -> Volume4D:
    return from_operational_volume(ov(x0, y0, x1, y1, **kw), FRAME)


def test_intersection_is_layered_time_altitude_footprint():
    a = vol(0, 0, 100, 100)
    assert a.intersects(vol(50, 50, 150, 150))
    assert a.intersects(vol(50, 50, 150, 150), frame=FRAME)
    # same place, disjoint time; touching in time (end == start) is not an overlap
    assert not a.intersects(vol(0, 0, 100, 100, t0=T0 + 60, t1=T0 + 120))
    assert a.intersects(vol(0, 0, 100, 100, t0=T0 + 59.9, t1=T0 + 120))
    # same place and time, disjoint altitude bands; touching bands do not overlap
    assert not a.intersects(vol(0, 0, 100, 100, lo=150, hi=200))
    assert a.intersects(vol(0, 0, 100, 100, lo=149.5, hi=200))
    # footprints 1 m apart vs 1 m overlapping, compared in a local plane
    assert not a.intersects(vol(101, 0, 200, 100))
    assert a.intersects(vol(99, 0, 200, 100))
    # symmetric
    b = vol(99, 0, 200, 100)
    assert b.intersects(a)


def test_f3548_time_rounds_down_or_up_to_the_millisecond():
    assert f3548_time(T0 + 0.0009)["value"] == "2025-01-15T08:00:00.000Z"
    assert f3548_time(T0 + 0.0009, round_up=True)["value"] == "2025-01-15T08:00:00.001Z"
    assert f3548_time(T0, round_up=True)["value"] == "2025-01-15T08:00:00.000Z"
