"""The F3548 decision table (app/domain/f3548_rules.py): every row, the intent checks and GEN0500.

Expectations are written from the requirement texts, independently of the table: a conflict is
allowed with a lower priority, for off-nominal states, for equal priority where the jurisdiction
allows it, and for a pre-existing conflict only when modifying an Activated intent. Geometry for
GEN0500 is placed with geodesic offsets (pyproj.Geod), not with the local frame the rule uses.
"""

from __future__ import annotations

import itertools
import time

import pytest
from pyproj import Geod

from app.domain import f3548_rules as r
from app.domain.volume4d import Volume4D

A = r.Action
REL = r.Relative
GEOD = Geod(ellps="WGS84")
REQUIREMENT = {
    (A.PLAN, REL.HIGHER): "SCD0015",
    (A.MODIFY_ACCEPTED, REL.HIGHER): "SCD0020",
    (A.ACTIVATE, REL.HIGHER): "SCD0025",
    (A.MODIFY_ACTIVATED, REL.HIGHER): "SCD0030",
    (A.PLAN, REL.EQUAL): "SCD0035",
    (A.MODIFY_ACCEPTED, REL.EQUAL): "SCD0040",
    (A.ACTIVATE, REL.EQUAL): "SCD0045",
    (A.MODIFY_ACTIVATED, REL.EQUAL): "SCD0050",
}


def expected_allowed(action: r.Action, rel: r.Relative, pre: bool, same_ok: bool) -> bool:
    if action is A.OFF_NOMINAL or rel is REL.LOWER:
        return True
    if rel is REL.EQUAL and same_ok:
        return True
    return pre and action is A.MODIFY_ACTIVATED


def test_table_covers_every_combination_once():
    combos = set(itertools.product(A, REL, (False, True), (False, True)))
    impossible = {(A.PLAN, rel, True, s) for rel in REL for s in (False, True)}
    assert set(r.TABLE) == combos - impossible
    assert len(r.TABLE) == 54


@pytest.mark.parametrize("row", sorted(r.TABLE, key=str), ids=lambda k: "-".join(map(str, k)))
def test_table_row(row):
    action, rel, pre, same_ok = row
    d = r.TABLE[row]
    assert d.allowed is expected_allowed(action, rel, pre, same_ok)
    if not d.allowed:
        assert d.requirement == REQUIREMENT[(action, rel)]
    # the same row reached from concrete priorities through decide() and first_blocking()
    ours = 5
    theirs = {REL.HIGHER: 6, REL.EQUAL: 5, REL.LOWER: 2}[rel]
    assert r.decide(action, ours, theirs, pre, same_ok) == d
    blocked = r.first_blocking(action, ours, [r.ConflictFact("other", theirs, pre)], same_ok)
    assert (blocked is None) is d.allowed
    if blocked is not None:
        assert blocked.other_id == "other" and blocked.decision == d


def test_plan_has_no_preexisting_conflict():
    with pytest.raises(ValueError):
        r.decide(A.PLAN, 1, 1, True, False)
    # first_blocking ignores a stale "pre-existing" flag on a new plan (there is no earlier version)
    blocked = r.first_blocking(A.PLAN, 1, [r.ConflictFact("x", 2, preexisting=True)], False)
    assert blocked is not None and blocked.decision.requirement == "SCD0015"


def test_first_blocking_reports_the_forbidding_conflict_among_allowed_ones():
    facts = [r.ConflictFact("low", 1), r.ConflictFact("high", 9), r.ConflictFact("eq", 5)]
    blocked = r.first_blocking(A.ACTIVATE, 5, facts, same_priority_allowed=True)
    assert blocked is not None and blocked.other_id == "high"
    assert r.first_blocking(A.ACTIVATE, 5, facts[:1], same_priority_allowed=False) is None


@pytest.mark.parametrize(
    "current,target,action",
    [
        (None, "Accepted", A.PLAN),
        ("Accepted", "Accepted", A.MODIFY_ACCEPTED),
        (None, "Activated", A.ACTIVATE),
        ("Accepted", "Activated", A.ACTIVATE),
        ("Activated", "Activated", A.MODIFY_ACTIVATED),
        ("Nonconforming", "Activated", A.MODIFY_ACTIVATED),
        ("Activated", "Nonconforming", A.OFF_NOMINAL),
        ("Accepted", "Contingent", A.OFF_NOMINAL),
    ],
)
def test_action_for(current, target, action):
    assert r.action_for(current, target) is action


@pytest.mark.parametrize(
    "current,target", [("Activated", "Accepted"), ("Contingent", "Activated"), (None, "Nonconforming")]
)
def test_action_for_refuses_invalid_transitions(current, target):
    with pytest.raises(ValueError):
        r.action_for(current, target)


# -------------------------------------------------------------------- intent checks


LON, LAT = -77.03, 38.88


def square(
    lon=LON, lat=LAT, side_m=100.0, t0=None, t1=None, lo=60.0, hi=120.0, east_offset_m=0.0
) -> Volume4D:
    """A geodesic square: south-west corner ``east_offset_m`` east of (lon, lat), sides ``side_m``."""
    now = time.time()
    t0 = now + 600 if t0 is None else t0
    t1 = t0 + 600 if t1 is None else t1
    sw_lon, sw_lat, _ = GEOD.fwd(lon, lat, 90.0, east_offset_m) if east_offset_m else (lon, lat, 0)
    se_lon, se_lat, _ = GEOD.fwd(sw_lon, sw_lat, 90.0, side_m)
    ne_lon, ne_lat, _ = GEOD.fwd(se_lon, se_lat, 0.0, side_m)
    nw_lon, nw_lat, _ = GEOD.fwd(sw_lon, sw_lat, 0.0, side_m)
    return Volume4D(((sw_lon, sw_lat), (se_lon, se_lat), (ne_lon, ne_lat), (nw_lon, nw_lat)), lo, hi, t0, t1)


def reqs(problems):
    return {p.requirement for p in problems}


def test_a_valid_plan_has_no_problem():
    now = time.time()
    assert r.intent_problems("Accepted", None, [square(t0=now + 60)], [], now) == []


def test_opin0030_plan_horizon():
    now = time.time()
    far = square(t0=now + 30 * 86400 + 3600)
    assert "OPIN0030" in reqs(r.intent_problems("Accepted", None, [far], [], now))
    near = square(t0=now + 29 * 86400)
    assert r.intent_problems("Accepted", None, [near], [], now) == []


def test_recently_ended_is_refused():
    now = time.time()
    ended = square(t0=now - 600, t1=now - 7)
    assert "USS0105,1" in reqs(r.intent_problems("Accepted", None, [ended], [], now))
    assert "USS0105,1" in reqs(r.intent_problems("Activated", None, [ended], [], now))
    running = square(t0=now - 600, t1=now + 60)
    assert r.intent_problems("Activated", None, [running], [], now) == []


def test_opin0020_vertex_limit():
    now = time.time()
    v = square(t0=now + 60)
    assert "OPIN0020" in reqs(r.intent_problems("Accepted", None, [v], [], now, vertices=10_001))
    assert r.intent_problems("Accepted", None, [v], [], now, vertices=10_000) == []
    assert r.vertex_count([v, v], circles=2) == 10


def test_opin0015_off_nominal_volumes_only_off_nominal():
    now = time.time()
    v = square(t0=now + 60)
    assert "OPIN0015" in reqs(r.intent_problems("Accepted", None, [v], [v], now))
    assert "OPIN0015" in reqs(r.intent_problems("Activated", "Accepted", [v], [v], now))
    assert "OPIN0015" in reqs(r.intent_problems("Nonconforming", "Activated", [v], [], now))
    assert r.intent_problems("Nonconforming", "Activated", [v], [v], now) == []
    assert r.intent_problems("Contingent", "Activated", [], [v], now) == []


def test_invalid_transition_is_a_problem():
    now = time.time()
    v = square(t0=now - 60)
    assert "F3548 lifecycle" in reqs(r.intent_problems("Accepted", "Activated", [v], [], now))


def test_opin0025_opin0040_discoverability_and_opin0035_manager():
    for s in ("Accepted", "Activated", "Nonconforming", "Contingent"):
        assert r.discoverable(s)
    for s in (None, "Ended", "Closed", "Cancelled", "Rejected", "Planned"):
        assert not r.discoverable(s)
    assert r.may_change("uss1", "uss1") and not r.may_change("uss1", "uss2")


# -------------------------------------------------------------------- GEN0500


@pytest.mark.parametrize(
    "offset_m,conflict",
    [
        (100.0 - 0.011, True),  # footprints overlap by 1.1 cm
        (100.0 - 0.010, True),  # by exactly 1 cm
        (100.0 - 1.0, True),
        (100.0 + 0.011, False),  # 1.1 cm apart
        (100.0 + 0.02, False),
        (100.0 + 5.0, False),
    ],
)
def test_gen0500_horizontal(offset_m, conflict):
    a = square()
    b = square(t0=a.time_start, t1=a.time_end, east_offset_m=offset_m)
    assert r.volumes_conflict(a, b) is conflict
    assert r.volumes_conflict(b, a) is conflict


@pytest.mark.parametrize(
    "lo,hi,conflict",
    [
        (119.99, 150.0, True),  # 1 cm overlap in altitude
        (119.989, 150.0, True),
        (120.011, 150.0, False),  # 1.1 cm above
        (0.0, 59.989, False),  # 1.1 cm below
        (0.0, 60.01, True),
    ],
)
def test_gen0500_vertical(lo, hi, conflict):
    a = square()
    b = square(t0=a.time_start, t1=a.time_end, lo=lo, hi=hi)
    assert r.volumes_conflict(a, b) is conflict


def test_time_ranges_that_only_touch_do_not_conflict():
    a = square()
    b = square(t0=a.time_end, t1=a.time_end + 60)
    assert not r.volumes_conflict(a, b)
    c = square(t0=a.time_end - 0.001, t1=a.time_end + 60)
    assert r.volumes_conflict(a, c)


def test_tolerance_is_explicit():
    assert r.INTERSECTION_MINIMUM_PRECISION_M == 0.01
    assert 0 < r.CONFLICT_TOLERANCE_M < r.INTERSECTION_MINIMUM_PRECISION_M
    a = square()
    # the volume4d rule the planner uses agrees on both GEN0500 bounds
    over = square(t0=a.time_start, t1=a.time_end, east_offset_m=100.0 - 0.011)
    apart = square(t0=a.time_start, t1=a.time_end, east_offset_m=100.0 + 0.011)
    assert a.intersects(over) and not a.intersects(apart)
    assert r.any_conflict([a], [apart, over]) and not r.any_conflict([a], [apart])
