"""``python -m app route``: JSON output, exit 3 on no route, exit 2 on bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from shapely.geometry import box

from app.cli import main
from tests.unit.planner_helpers import DC_PATH, REPO, scenario, square_ring


def _run(capsys, *args):
    code = main(["route", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_output_for_a_dc_route(capsys):
    code, out, _ = _run(
        capsys,
        "--airspace",
        str(DC_PATH),
        "--from",
        "0",
        "--to",
        "2",
        "--depart",
        "2026-05-01T12:00:00Z",
        "--json",
    )
    assert code == 0
    doc = json.loads(out)
    for key in ("length_m", "direct_m", "seconds", "expanded", "waypoints", "eta", "shortest_m", "arrival"):
        assert key in doc
    assert doc["direct_m"] == pytest.approx(10_004, abs=5)
    assert doc["shortest_m"] <= doc["length_m"] <= 1.01 * doc["shortest_m"]
    assert len(doc["waypoints"]) == len(doc["eta"]) >= 2
    lon, lat = doc["waypoints"][0]
    assert -78 < lon < -76 and 38 < lat < 40
    assert doc["departure"] == "2026-05-01T12:00:00.000Z"


def test_demo_city_is_the_default(capsys):
    code, out, _ = _run(capsys, "--from", "A", "--to", "E", "--json")
    assert code == 0
    assert json.loads(out)["airspace"] == "demo-city"


def test_no_route_exits_3_with_reason(tmp_path, capsys):
    doc = scenario(
        box(-2000, -2000, 2000, 2000),
        [("wall", square_ring(1200.0, 0.0, 400.0, 250.0), {})],
        {"W": (-1500.0, 0.0), "E": (1200.0, 0.0)},
    )
    path = tmp_path / "walled.geojson"
    path.write_text(json.dumps(doc))
    code, out, _ = _run(capsys, "--airspace", str(path), "--from", "W", "--to", "E", "--json")
    assert code == 3
    doc = json.loads(out)
    assert doc["error"] == "no_route" and "unreachable" in doc["reason"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--from", "A", "--to", "Z"], "unknown vertiport 'Z'"),
        (["--from", "A", "--to", "A"], "must be different"),
        (["--from", "A", "--to", "B", "--depart", "tomorrow"], "--depart"),
        (["--from", "A", "--to", "B", "--depart", "2026-05-01T12:00:00"], "time zone"),
        (["--from", "A", "--to", "B", "--clearance", "-5"], "--clearance"),
        (["--from", "A", "--to", "B", "--clearance", "2000"], "invalid scenario"),
        (["--airspace", "/nonexistent/x.geojson", "--from", "A", "--to", "B"], "cannot read"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, args, message):
    code, out, err = _run(capsys, *args, "--json")
    assert code == 2
    assert out == ""
    assert message in err and err.count("\n") == 1


def test_module_entry_point_runs():
    proc = subprocess.run(
        [sys.executable, "-m", "app", "route", "--from", "B", "--to", "I", "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["to"] == "I"
