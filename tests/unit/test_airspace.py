"""Scenario parsing and validation: the demo city, the DC airspace, and every problem reported at once."""

from __future__ import annotations

import json

import pytest
from shapely.geometry import Point, Polygon, box

from app.domain.airspace import ScenarioError, format_time, load_scenario, parse_scenario, parse_time
from tests.unit.planner_helpers import DC_PATH, DEMO_PATH, feature, scenario


def test_demo_city_is_valid_and_as_designed():
    airspace = load_scenario(DEMO_PATH)
    assert sorted(airspace.vertiports) == list("ABCDEFGHIJ")
    assert 8 <= len(airspace.nfzs) <= 12 and all(z.is_static for z in airspace.nfzs)
    minx, miny, maxx, maxy = airspace.bounds.bounds
    assert 11_000 < maxx - minx < 13_000 and 11_000 < maxy - miny < 13_000
    # concave shapes: every NFZ is noticeably smaller than its convex hull
    assert all(z.polygon.area < 0.9 * z.polygon.convex_hull.area for z in airspace.nfzs)
    # not Washington DC
    assert abs(airspace.frame.lon0 - (-77.03)) > 1.0


def test_dc_scenario_parses():
    airspace = load_scenario(DC_PATH)
    assert len(airspace.vertiports) == 10 and len(airspace.nfzs) == 14


def test_every_problem_is_reported_at_once():
    bowtie = Polygon([(0, 0), (100, 100), (100, 0), (0, 100)])  # self-intersecting
    doc = scenario(
        box(-2000, -2000, 2000, 2000),
        [
            ("z1", box(-500, -500, 500, 500), {}),
            ("z1", box(800, 800, 900, 900), {}),  # duplicate id
            ("bow", bowtie, {}),
            ("alt", box(1000, -100, 1100, 0), {"altitude_lower_m": 300, "altitude_upper_m": 100}),
            (
                "tfr",
                box(1200, -100, 1300, 0),
                {"time_start": "2026-01-01T10:00:00Z", "time_end": "2026-01-01T09:00:00Z"},
            ),
            ("far", box(50_000, 50_000, 50_100, 50_100), {}),
        ],
        {"in-nfz": (0.0, 0.0), "near": (-530.0, 0.0), "outside": (5000.0, 0.0), "edge": (1980.0, 0.0)},
    )
    doc["features"].append(
        {"type": "Feature", "properties": {"kind": "heliport", "id": "x"}, "geometry": None}
    )
    doc["features"].append(feature("vertiport", Point(100, 1500), id="in-nfz", name="dup"))
    with pytest.raises(ScenarioError) as info:
        parse_scenario(doc)
    problems = "\n".join(info.value.problems)
    for expected in [
        "'z1': duplicate id",
        "'bow': invalid polygon",
        "'alt': altitude_lower_m",
        "'tfr': time_end must be after time_start",
        "'far': lies entirely outside",
        "'in-nfz': inside no-fly zone 'z1'",
        "'near': 30.0 m from no-fly zone 'z1'",
        "'outside': outside the operational bounds",
        "'edge':",
        "unknown kind 'heliport'",
        "vertiport 'in-nfz': duplicate id",
    ]:
        assert expected in problems, expected
    assert len(info.value.problems) >= 11


def test_clearance_parameter_changes_validation():
    doc = scenario(
        box(-2000, -2000, 2000, 2000), [("z", box(-500, -500, 500, 500), {})], {"v": (-600.0, 0.0)}
    )
    assert "v" in parse_scenario(doc, clearance_m=50).vertiports
    with pytest.raises(ScenarioError, match="closer than the clearance 150"):
        parse_scenario(doc, clearance_m=150)


def test_bounds_are_required_and_files_must_be_json(tmp_path):
    with pytest.raises(ScenarioError, match="exactly one operational_bounds"):
        parse_scenario({"type": "FeatureCollection", "features": []})
    with pytest.raises(ScenarioError, match="FeatureCollection"):
        parse_scenario({"type": "Feature"})
    bad = tmp_path / "bad.geojson"
    bad.write_text("{not json")
    with pytest.raises(ScenarioError, match="not valid JSON"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.geojson")


def test_temporary_nfz_round_trip():
    doc = scenario(
        box(-2000, -2000, 2000, 2000),
        [("tfr", box(-100, -100, 100, 100), {"time_start": "2026-01-01T10:00:00Z", "altitude_upper_m": 120})],
        {"v": (-1000.0, 0.0)},
    )
    airspace = parse_scenario(doc)
    zone = airspace.nfzs[0]
    assert not zone.is_static and zone.time_end is None and zone.altitude_upper_m == 120
    assert zone.active_during(parse_time("2026-01-01T11:00:00Z"), parse_time("2026-01-01T12:00:00Z"))
    assert not zone.active_during(0.0, 10.0)
    again = parse_scenario(json.loads(json.dumps(airspace.to_geojson())))
    assert again.nfzs[0].time_start == zone.time_start
    assert format_time(zone.time_start) == "2026-01-01T10:00:00.000Z"
    with pytest.raises(ValueError):
        parse_time("2026-01-01T10:00:00")  # no zone
