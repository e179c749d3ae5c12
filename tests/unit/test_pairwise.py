"""The independent pairwise checker against a brute-force reference and hand-made cases."""

from __future__ import annotations

import itertools
import random

import pytest
from shapely.geometry import box

from app.domain.geo import LocalFrame
from app.verification import pairwise
from app.verification.pairwise import Conflict, VolumeFormatError, conflicting_contracts, find_conflicts

FRAME = LocalFrame(-77.03, 38.90)
T0 = 1_736_928_000.0  # a fixed instant (2025-01-15)


def iso(t: float) -> str:
    from datetime import UTC, datetime

    return datetime.fromtimestamp(t, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def f3548(x0, y0, x1, y1, t0, t1, lo=100.0, hi=150.0) -> dict:
    """A published Volume4D dict for a local-metre box (written by hand, not by app.domain)."""
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    verts = []
    for x, y in corners:
        lon, lat = FRAME.point_to_wgs84(x, y)
        verts.append({"lng": lon, "lat": lat})
    return {
        "volume": {
            "outline_polygon": {"vertices": verts},
            "altitude_lower": {"value": lo, "reference": "W84", "units": "M"},
            "altitude_upper": {"value": hi, "reference": "W84", "units": "M"},
        },
        "time_start": {"value": iso(t0), "format": "RFC3339"},
        "time_end": {"value": iso(t1), "format": "RFC3339"},
    }


def test_hand_made_cases():
    contracts = {
        "a": [f3548(0, 0, 100, 100, T0, T0 + 60), f3548(100, 0, 200, 100, T0 + 60, T0 + 120)],
        "b": [f3548(50, 50, 150, 150, T0 + 30, T0 + 90)],  # crosses both of a's
        "c": [f3548(0, 0, 90, 100, T0 + 60, T0 + 120)],  # inside a[0]'s place, touching it in time only
        "d": [f3548(0, 0, 100, 100, T0, T0 + 60, lo=150, hi=200)],  # a[0]'s place and time, above it
        "e": [f3548(101, 0, 200, 100, T0, T0 + 60)],  # 1 m east of a[0]
        "f": [f3548(190, 0, 300, 100, T0 + 100, T0 + 200)],  # overlaps a[1] only
    }
    got = find_conflicts(contracts)
    assert got == [
        Conflict("a", 0, "b", 0),
        Conflict("a", 1, "b", 0),
        Conflict("a", 1, "f", 0),
        Conflict("b", 0, "c", 0),
        Conflict("b", 0, "e", 0),
    ]
    # footprints that only touch do intersect
    touch = {"a": [f3548(0, 0, 100, 100, T0, T0 + 60)], "t": [f3548(100, 0, 200, 100, T0, T0 + 60)]}
    assert find_conflicts(touch) == [Conflict("a", 0, "t", 0)]
    assert conflicting_contracts(got) == {("a", "b"), ("a", "f"), ("b", "c"), ("b", "e")}


def test_volumes_of_one_contract_never_conflict_with_each_other():
    same = [f3548(0, 0, 100, 100, T0, T0 + 60), f3548(50, 0, 150, 100, T0 + 30, T0 + 90)]
    assert find_conflicts({"only": same}) == []
    assert find_conflicts({}) == []


def brute_force(contracts: dict[str, list[tuple]]) -> list[Conflict]:
    """O(n^2) reference in the service's local frame (boxes are given in local metres)."""
    flat = [(cid, k, b) for cid, boxes in contracts.items() for k, b in enumerate(boxes)]
    out = []
    for (ca, ka, a), (cb, kb, b) in itertools.combinations(flat, 2):
        if ca == cb:
            continue
        (ax0, ay0, ax1, ay1, at0, at1, alo, ahi) = a
        (bx0, by0, bx1, by1, bt0, bt1, blo, bhi) = b
        if (
            at0 < bt1
            and bt0 < at1
            and alo < bhi
            and blo < ahi
            and box(ax0, ay0, ax1, ay1).intersects(box(bx0, by0, bx1, by1))
        ):
            out.append(Conflict(*sorted([(ca, ka), (cb, kb)])[0], *sorted([(ca, ka), (cb, kb)])[1]))
    return sorted(out)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_matches_brute_force_on_random_volumes(seed, monkeypatch):
    rng = random.Random(seed)
    boxes: dict[str, list[tuple]] = {}
    for c in range(40):
        cid = f"c{c:02d}"
        boxes[cid] = []
        for _ in range(rng.randint(1, 8)):
            # edges at ...3 and ...7 (mod 10 m): never within 4 m of touching, so no frame can disagree
            x0, y0 = 10 * rng.randint(0, 300) + 3, 10 * rng.randint(0, 300) + 3
            w, h = 10 * rng.randint(1, 40) + 4, 10 * rng.randint(1, 40) + 4
            t0 = T0 + rng.randint(0, 3600)
            lo = 10.0 * rng.randint(0, 5)
            boxes[cid].append(
                (x0, y0, x0 + w, y0 + h, t0, t0 + rng.randint(10, 400), lo, lo + 20.0 + rng.randint(0, 30))
            )
    published = {cid: [f3548(*b) for b in bs] for cid, bs in boxes.items()}
    expected = brute_force(boxes)
    assert len(expected) > 10  # the case is not trivially empty
    assert find_conflicts(published) == expected
    # tiny blocks exercise the block boundaries of the sweep
    monkeypatch.setattr(pairwise, "BLOCK_PAIRS", 7)
    assert find_conflicts(published) == expected


def test_circle_outline_is_checked_too():
    lon, lat = FRAME.point_to_wgs84(0, 0)
    circle = {
        "volume": {
            "outline_circle": {"center": {"lng": lon, "lat": lat}, "radius": {"value": 100.0, "units": "M"}},
            "altitude_lower": {"value": 100, "reference": "W84", "units": "M"},
            "altitude_upper": {"value": 150, "reference": "W84", "units": "M"},
        },
        "time_start": {"value": iso(T0), "format": "RFC3339"},
        "time_end": {"value": iso(T0 + 60), "format": "RFC3339"},
    }
    near = f3548(95, -10, 200, 10, T0, T0 + 60)  # reaches 5 m into the circle
    far = f3548(105, -10, 200, 10, T0, T0 + 60)  # 5 m clear of it
    assert find_conflicts({"c": [circle], "n": [near]}) == [Conflict("c", 0, "n", 0)]
    assert find_conflicts({"c": [circle], "f": [far]}) == []


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d.pop("time_end"),
        lambda d: d["volume"].pop("altitude_lower"),
        lambda d: d["time_start"].update(value="2025-01-15T10:00:00"),
        lambda d: d["volume"]["altitude_upper"].update(reference="SFC"),
        lambda d: d["volume"]["outline_polygon"].update(vertices=[{"lng": 0, "lat": 0}]),
    ],
)
def test_unbounded_or_malformed_volumes_are_refused(mutate):
    d = f3548(0, 0, 10, 10, T0, T0 + 10)
    mutate(d)
    with pytest.raises(VolumeFormatError, match="contract x volume 0"):
        find_conflicts({"x": [d], "y": [f3548(0, 0, 10, 10, T0, T0 + 10)]})


def test_many_volumes():
    """A few thousand volumes in a dense area: the sweep still gives the brute-force answer."""
    rng = random.Random(7)
    boxes = {}
    for c in range(300):
        t = T0 + rng.randint(0, 1800)
        x, y = 10 * rng.randint(0, 500) + 3, 10 * rng.randint(0, 500) + 3
        row = []
        for _k in range(10):
            row.append((x, y, x + 104, y + 104, t, t + 30, 100.0, 150.0))
            x += 100 if rng.random() < 0.5 else -100
            t += 30
        boxes[f"{c:03d}"] = row
    published = {cid: [f3548(*b) for b in bs] for cid, bs in boxes.items()}
    assert find_conflicts(published) == brute_force(boxes)
