"""Altitude layers by course (app.domain.layers): the layer choice and the vicinity rule."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString, Point, box

from app.domain.layers import FlightBands, course_deg, flight_bands, layer_band, layer_of

BAND = (60.0, 120.0)


@pytest.mark.parametrize(
    ("dx", "dy", "course"),
    [(0, 1, 0.0), (1, 1, 45.0), (1, 0, 90.0), (0, -1, 180.0), (-1, 0, 270.0), (-1, 1, 315.0)],
)
def test_course_is_the_bearing_clockwise_from_north(dx, dy, course):
    assert course_deg((100.0, 200.0), (100.0 + 500 * dx, 200.0 + 500 * dy)) == pytest.approx(course)


@pytest.mark.parametrize(
    ("course", "layer"), [(0.0, 0), (89.999, 0), (90.0, 1), (179.9, 1), (180.0, 2), (270.0, 3), (359.99, 3)]
)
def test_quadrantal_layers(course, layer):
    assert layer_of(course, 4) == layer


def test_general_layer_counts_use_equal_sectors():
    assert [layer_of(c, 2) for c in (0.0, 179.0, 180.0, 359.0)] == [0, 0, 1, 1]  # semicircular
    assert [layer_of(c, 3) for c in (0.0, 119.9, 120.0, 240.0, 360.0)] == [0, 0, 1, 2, 0]
    assert layer_of(123.0, 1) == 0
    with pytest.raises(ValueError):
        layer_of(0.0, 0)


def test_layer_bands_split_the_band_evenly():
    assert [layer_band(BAND, 4, k) for k in range(4)] == [(60, 75), (75, 90), (90, 105), (105, 120)]
    assert layer_band(BAND, 1, 0) == BAND


def test_one_layer_means_no_layering():
    assert flight_bands(BAND, 1, (0.0, 0.0), (1000.0, 0.0), 1000.0) is None


def test_flight_bands_by_course_with_the_climb_band_near_the_endpoints():
    b = flight_bands(BAND, 4, (0.0, 0.0), (-3000.0, 100.0), 1000.0, slack_m=3.0)  # course ~272: layer 3
    assert b is not None
    assert b.cruise == (105.0, 120.0)
    assert b.vicinity == (60.0, 120.0)
    assert b.envelope == (60.0, 120.0)
    low = flight_bands(BAND, 4, (0.0, 0.0), (0.0, 3000.0), 1000.0)  # north: layer 0
    assert low is not None and low.cruise == (60.0, 75.0) and low.envelope == (60.0, 75.0)


def _bands(vicinity_m=1000.0, slack_m=0.0) -> FlightBands:
    b = flight_bands(BAND, 4, (0.0, 0.0), (5000.0, 0.0), vicinity_m, slack_m)
    assert b is not None
    return b


def test_footprint_rule_is_distance_to_either_endpoint():
    b = _bands()
    assert b.band_of(Point(999.0, 0.0).buffer(0.5)) == b.vicinity
    assert b.band_of(Point(1001.0, 0.0).buffer(0.5)) == b.cruise
    assert b.band_of(box(4010.0, -5.0, 4020.0, 5.0)) == b.vicinity  # near the destination
    assert b.band_of(box(2000.0, -5.0, 3000.0, 5.0)) == b.cruise
    assert b.band_of(box(-5.0, -5.0, 5000.0, 5.0)) == b.vicinity  # touches both: vicinity


def test_segment_rule_is_conservative_by_slack_and_pad():
    b = _bands(slack_m=3.0)
    p = np.array([[1040.0, 0.0], [1050.0, 500.0], [2500.0, -1000.0], [5000.0, 1050.0]])
    q = np.array([[3000.0, 0.0], [3000.0, 500.0], [2500.0, 1000.0], [5000.0, 2000.0]])
    assert b.segments_near(p, q).tolist() == [False, False, False, False]
    assert b.segments_near(p, q, pad_m=54.0).tolist() == [True, False, False, True]
    pt = np.array([[0.0, 0.0]])  # a point (zero-length leg) at the origin
    assert b.segments_near(pt, pt).tolist() == [True]


def test_a_piece_containing_a_vicinity_footprint_is_vicinity():
    """Monotone under containment: a footprint within vicinity_m of an endpoint lies only in pieces
    (a segment buffered by the pad) that the segment rule counts as vicinity."""
    b = _bands(slack_m=3.0)
    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(300):
        p, q = rng.uniform(-500, 5500, (2, 2))
        piece = LineString([p, q]).buffer(54.0)
        c = p + rng.uniform() * (q - p) + rng.uniform(-60, 60, 2)  # a footprint in the piece
        foot = piece.intersection(Point(c).buffer(rng.uniform(5, 300)))
        if foot.is_empty or foot.area == 0:
            continue
        if b.band_of(foot) == b.vicinity:
            hits += 1
            assert b.segments_near(p[None], q[None], pad_m=54.0)[0]
    assert hits > 20


def test_a_footprint_reaching_past_its_piece_by_the_slack_is_still_covered():
    """A piece 1055 m from the origin (buffered by 54 m: 1001 m) holds an OV reaching 3 m past it (the
    footprint margin, 998 m: vicinity): the piece counts as vicinity by its slack and pad."""
    b = _bands(slack_m=3.0)
    p, q = np.array([[-1055.0, -500.0]]), np.array([[-1055.0, 500.0]])
    foot = box(-1055.0 + 54.0, -10.0, -1055.0 + 57.0, 10.0)
    assert b.band_of(foot) == b.vicinity
    assert b.segments_near(p, q, pad_m=54.0)[0]
    assert not b.segments_near(p, q, pad_m=0.0)[0]
    assert not _bands(slack_m=0.0).segments_near(p, q, pad_m=54.0)[0]
