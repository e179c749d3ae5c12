"""Input limits: each refused input gives a clear LimitError; the body limit gives 413 problem+json."""

from __future__ import annotations

import math
import time

import pytest
from fastapi import FastAPI, Request
from fastapi.testclient import TestClient
from pydantic import BaseModel, ValidationError

from app.api.limits import (
    AltitudeM,
    BodySizeLimitMiddleware,
    Latitude,
    LimitError,
    LimitSettings,
    Longitude,
    LonLatRing,
    check_altitudes,
    check_area,
    check_lon_lat,
    check_polygon,
    check_time_window,
    geodesic_area_km2,
)

SQUARE = [(-77.05, 38.88), (-77.00, 38.88), (-77.00, 38.92), (-77.05, 38.92)]
NOW = 1_736_928_000.0  # a fixed "now" (2025-01-15), passed explicitly


def test_a_good_polygon_passes_and_a_closing_vertex_is_allowed():
    assert check_polygon(SQUARE).area > 0
    assert len(check_polygon([*SQUARE, SQUARE[0]]).exterior.coords) == 5


@pytest.mark.parametrize(
    ("vertices", "needle"),
    [
        (SQUARE[:2], "at least 3"),
        ([SQUARE[0], SQUARE[1], SQUARE[0]], "at least 3"),  # closing vertex does not count
        ([(-77.05, 38.88), (-77.0, 38.92), (-77.0, 38.88), (-77.05, 38.92)], "intersects itself"),  # bow tie
        ([(0, 0), (1, 0), (2, 0)], "no area"),  # collinear
        ([(0, 0), (1, 0), (1, 1), (1, 0), (0, 1)], "repeat a vertex"),
        ([(0, 0), (200, 0), (0, 1)], "longitude 200"),
        ([(0, 0), (1, 0), (0, -91)], "latitude -91"),
        ([(0, 0), (1, 0), (0, math.nan)], "finite"),
        ([(0, 0), (1, 0, 5), (0, 1)], "[lon, lat]"),
        ([(-179.9, 0), (179.9, 0), (179.9, 1)], "antimeridian"),
    ],
)
def test_bad_polygons_are_refused(vertices, needle):
    with pytest.raises(LimitError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        check_polygon(vertices, field="area")


def test_vertex_count_limit_is_f3548s_10000():
    n = 10_001
    ring = [(math.cos(2 * math.pi * k / n) * 0.01, math.sin(2 * math.pi * k / n) * 0.01) for k in range(n)]
    with pytest.raises(LimitError, match="at most 10000 vertices, got 10001"):
        check_polygon(ring)
    check_polygon(ring[:10_000:2])
    with pytest.raises(LimitError, match="at most 10 vertices"):
        check_polygon(ring[:20], max_vertices=10)  # a configured, smaller limit


def test_area_limit_uses_the_geodesic_area():
    # a 1 degree square at the equator is about 111.3 km x 110.6 km
    deg = check_polygon([(0, 0), (1, 0), (1, 1), (0, 1)])
    assert geodesic_area_km2(deg) == pytest.approx(12308, rel=0.01)
    with pytest.raises(LimitError, match="more than the maximum of 10000 km"):
        check_area(deg, 10_000)
    assert check_area(deg, 20_000) == pytest.approx(12308, rel=0.01)
    with pytest.raises(LimitError, match="maximum"):
        check_polygon([(0, 0), (1, 0), (1, 1), (0, 1)], max_area_km2=100)


def test_lon_lat_range():
    check_lon_lat(-180, 90)
    for lon, lat in [(-180.01, 0), (0, 90.5), (math.inf, 0)]:
        with pytest.raises(LimitError):
            check_lon_lat(lon, lat)


def test_time_window_limits():
    check_time_window(NOW + 60, NOW + 600, now=NOW)
    check_time_window(NOW - 60, NOW + 600, now=NOW)  # already started but not over: fine
    with pytest.raises(LimitError, match="time_end must be after time_start"):
        check_time_window(NOW + 600, NOW + 600, now=NOW)
    with pytest.raises(LimitError, match="time_end must be after time_start"):
        check_time_window(NOW + 600, NOW + 60, now=NOW)
    with pytest.raises(LimitError, match="in the past"):
        check_time_window(NOW - 600, NOW - 60, now=NOW)
    with pytest.raises(LimitError, match="30 days ahead"):
        check_time_window(NOW + 30 * 86400 + 1, NOW + 31 * 86400, now=NOW)
    check_time_window(NOW + 30 * 86400 - 1, NOW + 31 * 86400, now=NOW)
    with pytest.raises(LimitError, match="7 days ahead"):
        check_time_window(NOW + 8 * 86400, NOW + 9 * 86400, now=NOW, horizon_days=7)
    with pytest.raises(LimitError, match="finite"):
        check_time_window(NOW, math.inf, now=NOW)
    # the default "now" is the clock
    with pytest.raises(LimitError, match="in the past"):
        check_time_window(time.time() - 20, time.time() - 10)


def test_altitude_limits():
    check_altitudes(60.0, 120.0)
    with pytest.raises(LimitError, match=r"altitude_lower \(130.0 m\) is above altitude_upper \(120.0 m\)"):
        check_altitudes(130.0, 120.0)
    with pytest.raises(LimitError, match="empty"):
        check_altitudes(120.0, 120.0)
    with pytest.raises(LimitError, match="outside"):
        check_altitudes(0.0, 2e5)
    with pytest.raises(LimitError, match="finite"):
        check_altitudes(math.nan, 10.0)


def test_limit_error_names_the_field_and_is_a_value_error():
    with pytest.raises(ValueError) as info:
        check_altitudes(5.0, 1.0, field="volumes[2].volume")
    assert info.value.field == "volumes[2].volume.altitude_lower"
    assert str(info.value).startswith("volumes[2].volume.altitude_lower: ")


class Area(BaseModel):
    ring: LonLatRing
    lon: Longitude = 0.0
    lat: Latitude = 0.0
    alt: AltitudeM = 0.0


def test_pydantic_building_blocks():
    Area(ring=[list(p) for p in SQUARE])
    bow = [[-77.05, 38.88], [-77.0, 38.92], [-77.0, 38.88], [-77.05, 38.92]]
    with pytest.raises(ValidationError, match="intersects itself"):
        Area(ring=bow)
    with pytest.raises(ValidationError):
        Area(ring=[[0, 0], [1, 0]])
    with pytest.raises(ValidationError):
        Area(ring=[list(p) for p in SQUARE], lat=95)
    with pytest.raises(ValidationError):
        Area(ring=[list(p) for p in SQUARE], alt=math.inf)


def test_settings_defaults_follow_f3548():
    s = LimitSettings()
    assert s.max_vertices == 10_000 and s.max_plan_horizon_days == 30
    with pytest.raises(ValidationError):
        LimitSettings(max_vertices=20_000)


def body_app(limit: int) -> FastAPI:
    app = FastAPI()

    @app.post("/echo")
    async def echo(request: Request) -> dict:
        return {"received": len(await request.body())}

    @app.post("/area")
    async def area(body: Area) -> dict:
        return {"vertices": len(body.ring)}

    app.add_middleware(BodySizeLimitMiddleware, max_bytes=limit)
    return app


def test_body_over_the_limit_is_413_problem_json():
    client = TestClient(body_app(1024))
    assert client.post("/echo", content=b"x" * 1024).json() == {"received": 1024}
    r = client.post("/echo", content=b"x" * 1025)
    assert r.status_code == 413
    assert r.headers["content-type"] == "application/problem+json"
    assert r.json()["status"] == 413 and "1024 bytes" in r.json()["detail"]


def test_chunked_body_over_the_limit_is_413_and_under_it_is_replayed_whole():
    client = TestClient(body_app(1024))

    def chunks(n: int, size: int):
        for _ in range(n):
            yield b"y" * size

    r = client.post("/echo", content=chunks(3, 300))  # no Content-Length: chunked
    assert r.json() == {"received": 900}
    r = client.post("/echo", content=chunks(5, 300))
    assert r.status_code == 413 and r.json()["title"] == "Content Too Large"


def test_a_validation_failure_through_fastapi_is_a_4xx():
    client = TestClient(body_app(1 << 20))
    assert client.post("/area", json={"ring": [list(p) for p in SQUARE]}).json() == {"vertices": 4}
    r = client.post(
        "/area", json={"ring": [[-77.05, 38.88], [-77.0, 38.92], [-77.0, 38.88], [-77.05, 38.92]]}
    )
    assert r.status_code == 422 and "intersects itself" in r.text


def test_nul_characters_are_refused_with_400():
    client = TestClient(body_app(1 << 20))
    r = client.post("/echo?owner=a%00b", content=b"{}")
    assert r.status_code == 400 and r.headers["content-type"] == "application/problem+json"
    r = client.post("/echo", content=b'{"name": "a\\u0000b"}')
    assert r.status_code == 400 and "NUL" in r.json()["detail"]
    assert client.post("/echo", content=b'{"name": "ab"}').json() == {"received": 14}
