"""The space-time grid behind the planner's time checks gives exactly the brute-force answers."""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import LineString, Point, box

from app.domain.occupancy import Obstacle4D, OccupancyIndex
from app.domain.planning.deconflict import TimeChecker, peak_normalised_density

SEP = 54.0


def _random_obstacles(rng: np.random.Generator, n: int) -> list[Obstacle4D]:
    out = []
    for i in range(n):
        x, y = rng.uniform(-3000, 3000, size=2)
        t0 = float(rng.uniform(0, 900))
        if i % 7 == 0:  # a big, long one: filed as wide
            foot = box(x - 2500, y - 2500, x + 2500, y + 2500)
            t1 = t0 + 3000.0
        else:
            foot = LineString([(x, y), (x + rng.uniform(-300, 300), y + rng.uniform(-300, 300))]).buffer(54.0)
            t1 = t0 + float(rng.uniform(5, 80))
        alt = (60.0, 120.0) if i % 5 else (300.0, 400.0)
        gauss = i % 3 == 0
        out.append(
            Obstacle4D(
                f"o{i // 4}",
                foot,
                t0,
                t1,
                alt[0],
                alt[1],
                (x, y) if gauss else None,
                ((400.0, 50.0), (50.0, 225.0)) if gauss else None,
            )
        )
    return out


def _brute(obstacles, p, q, w0, w1, band):
    """Reference: every obstacle against every connection (the planner's rule, written plainly)."""
    valid = np.ones(len(p), dtype=bool)
    delta = np.zeros(len(p))
    blockers = set()
    for i in range(len(p)):
        line = LineString([p[i], q[i]])
        lo, hi = np.minimum(p[i], q[i]), np.maximum(p[i], q[i])
        for o in obstacles:
            if not o.overlaps(w0[i], w1[i], band):
                continue
            d = shapely.distance(line, o.footprint)
            if d < SEP or d <= 0.0:
                valid[i] = False
                blockers.add(o.owner)
            if o.mean is not None:
                cov = np.asarray(o.cov)
                reach = 6.0 * math.sqrt(max(float(np.linalg.eigvalsh(cov).max()), 0.0))
                mu = np.asarray(o.mean)
                if np.all(lo - reach <= mu) and np.all(mu <= hi + reach):
                    dens = peak_normalised_density(
                        p[i : i + 1], q[i : i + 1], mu[None], np.linalg.inv(cov)[None]
                    )
                    delta[i] = max(delta[i], float(dens[0]))
    return valid, delta, blockers


def test_grid_checks_match_brute_force_through_adds_and_removes():
    rng = np.random.default_rng(5)
    obstacles = _random_obstacles(rng, 400)
    index = OccupancyIndex(bin_s=60.0, cell_m=500.0)
    by_owner: dict[str, list[Obstacle4D]] = {}
    for o in obstacles:
        by_owner.setdefault(o.owner, []).append(o)
    for owner, obs in by_owner.items():
        index.add(owner, obs)
    for owner in list(by_owner)[::3]:  # some leave, their rows are recycled by newcomers
        index.remove(owner)
        del by_owner[owner]
    for k, o in enumerate(_random_obstacles(np.random.default_rng(6), 60)):
        by_owner.setdefault(f"new{k // 3}", []).append(o)
        index.add(f"new{k // 3}", by_owner[f"new{k // 3}"])
    live = [o for obs in by_owner.values() for o in obs]
    assert len(index) == len(live) and len(index.grid) == len(live)

    m = 300
    p = rng.uniform(-3500, 3500, size=(m, 2))
    q = p + rng.uniform(-300, 300, size=(m, 2))
    q[:20] = p[:20]  # points (the endpoint checks)
    w0 = rng.uniform(0, 1000, size=m)
    w1 = w0 + rng.uniform(0, 40, size=m)
    band = (60.0, 120.0)
    checker = TimeChecker(index, [], SEP, 50.0, band, with_delta=True)
    owners: list[str] = []
    valid, delta = checker.check(p, q, w0, w1, owners=owners)
    ref_valid, ref_delta, ref_blockers = _brute(live, p, q, w0, w1, band)
    assert 0 < (~ref_valid).sum() < m  # the case exercises both answers
    np.testing.assert_array_equal(valid, ref_valid)
    np.testing.assert_allclose(delta, ref_delta, rtol=0, atol=1e-12)
    assert set(owners) == ref_blockers
    assert (delta > 0).any()

    # the legs of one expansion (all near one node): the union fast path
    for _ in range(40):
        node = rng.uniform(-3000, 3000, size=2)
        ang = rng.uniform(0, 2 * math.pi, size=8)
        pn = np.repeat(node[None], 8, axis=0)
        qn = pn + 300.0 * np.column_stack([np.cos(ang), np.sin(ang)])
        t = float(rng.uniform(0, 1000))
        w0n, w1n = np.full(8, t), np.full(8, t + 14.0)
        got = checker.check(pn, qn, w0n, w1n)
        ref = _brute(live, pn, qn, w0n, w1n, band)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-12)


def test_wide_obstacles_pair_with_every_query():
    index = OccupancyIndex(bin_s=60.0, cell_m=500.0)
    index.add("tfr", [Obstacle4D("tfr", Point(0, 0).buffer(20_000.0), 0.0, 7200.0)])  # huge: wide
    index.add("small", [Obstacle4D("small", Point(50_000, 0).buffer(50.0), 0.0, 60.0)])
    assert index.grid.wide and len(index.grid) == 2
    p = np.array([[15_000.0, 0.0], [49_900.0, 0.0], [30_000.0, 0.0]])
    checker = TimeChecker(index, [], SEP, 50.0, None, with_delta=False)
    valid, _ = checker.check(p, p + [100.0, 0.0], np.zeros(3), np.full(3, 10.0))
    assert valid.tolist() == [False, False, True]
    index.remove("tfr")
    assert not index.grid.wide
    valid, _ = checker.check(p, p + [100.0, 0.0], np.zeros(3), np.full(3, 10.0))
    assert valid.tolist() == [True, False, True]


def test_candidates_are_deduplicated_per_box_without_losing_any():
    from app.domain.occupancy_dedupe import unique_pairs, unique_rows

    rng = np.random.default_rng(9)
    stamp = np.full(50, -1, dtype=np.int64)
    rows = rng.integers(0, 50, size=400)
    got = unique_rows(rows, stamp, 7)
    assert sorted(got.tolist()) == sorted(set(rows.tolist()))
    box = np.sort(rng.integers(0, 6, size=400))
    b, r = unique_pairs(box, rows, stamp, 100)  # tokens 100..105 (fresh: above the 7 used before)
    assert sorted(zip(b.tolist(), r.tolist(), strict=True)) == sorted(
        set(zip(box.tolist(), rows.tolist(), strict=True))
    )
