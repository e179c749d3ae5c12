"""Bends in the contract assembly: small fleets and cohorts bent by a turn are covered by pieces.

Seen on the DC routes (30-degree turns of the A* arcs): the fleet is 1-2 m wide after BlueSky's
direct-to guidance, a validation aircraft on the other side of the bend bloats the fit's z to 8-14,
and the ellipse, scaled along its length too, reached 40-90 m ahead of or behind every aircraft and
out of the reservation corridor. Fleets of 20 (fewer than twice ``min_fit_points``) and cohort ellipses
were never split.
"""

from __future__ import annotations

import numpy as np
import shapely

from app.domain.contracts.fitting import FitSettings, base_z
from app.domain.contracts.footprint import build_contract, ellipse_vertices
from app.domain.contracts.sample_fits import SPLIT_Z_RATIO, fit_cohorts, fit_pieces, fit_samples
from app.domain.contracts.simulation import Traces

LIMIT = SPLIT_Z_RATIO * base_z(FitSettings().inclusion)
TURN_DEG = 30.0


def _bent(n: int, seed: int, samples: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) (samples, n) metres of a thin fleet (1-m lateral noise) 110 m long along y = 0, whose
    front 40 m has turned by TURN_DEG at x = 0; moving at 15 m/s."""
    rng = np.random.default_rng(seed)
    s = np.sort(rng.uniform(-70.0, 40.0, n))
    lat = rng.normal(0.0, 1.0, n)
    th = np.radians(TURN_DEG)
    x, y = [], []
    for k in range(samples):
        sk = s + 15.0 * k
        x.append(np.where(sk < 0, sk, sk * np.cos(th) - lat * np.sin(th)))
        y.append(np.where(sk < 0, lat, sk * np.sin(th) + lat * np.cos(th)))
    return np.array(x), np.array(y)


def _traces(x: np.ndarray, y: np.ndarray, cohort: np.ndarray | None = None) -> Traces:
    active = np.ones(x.shape, dtype=np.int64) if cohort is None else cohort.copy()
    return Traces(
        t=np.arange(len(x), dtype=float),
        x=x,
        y=y,
        alt=np.full(x.shape, 120.0),
        active=active,
        tas=np.full(x.shape, 15.0),
        chunk=np.zeros(len(x), dtype=np.int64),
        cohort=cohort,
    )


def _route_far(footprint: shapely.Polygon) -> float:
    """Largest distance (m) of the footprint's outline from the bent route through the fleet."""
    th = np.radians(TURN_DEG)
    route = shapely.LineString([(-300.0, 0.0), (0.0, 0.0), (300.0 * np.cos(th), 300.0 * np.sin(th))])
    return float(shapely.distance(route, shapely.points(np.asarray(footprint.exterior.coords))).max())


def _reach(footprint: shapely.Polygon, x: np.ndarray, y: np.ndarray) -> float:
    """How far (m) the footprint reaches beyond the aircraft positions' convex hull."""
    hull = shapely.convex_hull(shapely.multipoints(np.column_stack([x.ravel(), y.ravel()])))
    return float(shapely.distance(hull, shapely.points(np.asarray(footprint.exterior.coords))).max())


def test_a_small_bent_fleet_is_split_instead_of_one_bloated_ellipse() -> None:
    x, y = _bent(20, seed=2)  # 20 aircraft: the benchmark's fleet, fewer than 2 x min_fit_points
    tr = _traces(x, y)
    fits = fit_samples(tr, 0.0, FitSettings(), seed=0)
    assert fits[0].ellipse.z > 2.0 * LIMIT  # the bend bloats it (measured: z 7.6)
    pieces = fit_pieces(tr, 0.0, fits, FitSettings(), seed=0)
    assert list(pieces) == [0] and len(pieces[0]) >= 2
    assert all(p.ellipse.z <= LIMIT for p in pieces[0])
    one = build_contract(tr, 0.0, fits, 60.0, 5.0).ovs[0]
    split = build_contract(tr, 0.0, fits, 60.0, 5.0, pieces=pieces).ovs[0]
    assert split.footprint.area < 0.5 * one.footprint.area
    assert shapely.covers(split.footprint, shapely.points(x.ravel(), y.ravel())).all()
    # the bloated ellipse reaches far beyond the fleet, along the route and beside it; the pieces do not
    assert _reach(one.footprint, x, y) > 100.0 and _reach(split.footprint, x, y) < 25.0  # 176 m, 18 m
    assert _route_far(split.footprint) < 20.0 and _route_far(one.footprint) > 54.0  # 12 m, 85 m off the route


def test_a_fleet_that_the_split_would_not_shrink_keeps_its_ellipse() -> None:
    for seed in (0, 4):  # the same fleet shape, fits not bloated: no pieces
        tr = _traces(*_bent(20, seed=seed))
        fits = fit_samples(tr, 0.0, FitSettings(), seed=0)
        assert fits[0].ellipse.z <= LIMIT
        assert fit_pieces(tr, 0.0, fits, FitSettings(), seed=0) == {}
    # too few aircraft for a validation set: the fit holds every point, nothing to split
    tr = _traces(*_bent(15, seed=2))
    assert fit_pieces(tr, 0.0, fit_samples(tr, 0.0, FitSettings(), seed=0), FitSettings(), seed=0) == {}


def test_a_bloated_cohort_ellipse_is_replaced_by_pieces() -> None:
    # two re-injection groups: 20 aircraft bent around the corner (cohort 2), 12 far behind (cohort 1)
    bx, by = _bent(20, seed=2, samples=3)
    rng = np.random.default_rng(102)
    tail_x = rng.uniform(-260.0, -200.0, 12)[None, :] + 15.0 * np.arange(3)[:, None]
    tail_y = np.tile(rng.normal(0.0, 1.0, 12), (3, 1))
    x, y = np.hstack([bx, tail_x]), np.hstack([by, tail_y])
    cohort = np.tile(np.array([2] * 20 + [1] * 12), (3, 1))
    tr = _traces(x, y, cohort)
    blocks = fit_cohorts(tr, 0.0, FitSettings(), seed=0)
    bent = [b for b in blocks if b.pieces]
    assert len(blocks) == 2 and len(bent) == 1
    block = bent[0]
    for j, pieces in block.pieces.items():
        assert block.fits[j].ellipse.z > LIMIT and len(pieces) >= 2
        assert sum(p.ellipse.area() for p in pieces) < block.fits[j].ellipse.area()
    fits = fit_samples(tr, 0.0, FitSettings(), seed=0)
    pieces = fit_pieces(tr, 0.0, fits, FitSettings(), seed=0)
    ov = build_contract(tr, 0.0, fits, 60.0, 5.0, cohorts=blocks, pieces=pieces).ovs[0]
    assert shapely.covers(ov.footprint, shapely.points(x.ravel(), y.ravel())).all()
    for e in ov.ellipses:  # every ellipse the OV lists (fleet, cohorts, pieces) lies in its footprint
        assert ov.footprint.buffer(1e-6).covers(shapely.Polygon(ellipse_vertices([e])[0]))
    kept_rows = [j for j in range(len(block.fits)) if j not in block.pieces]
    kept = {id(block.fits[j].ellipse) for j in kept_rows}
    split = {id(p.ellipse) for ps in block.pieces.values() for p in ps}
    listed = {id(e) for e in ov.ellipses}
    assert kept <= listed and split <= listed
    assert not {id(block.fits[j].ellipse) for j in block.pieces} & listed  # the bloated ones are replaced
    # the bent group's ellipses stay near its aircraft (measured: 26 m), its bloated ones did not
    mine = [p.ellipse for ps in block.pieces.values() for p in ps]
    mine += [block.fits[j].ellipse for j in kept_rows]
    bloated = [block.fits[j].ellipse for j in block.pieces]
    assert max(_reach(shapely.Polygon(v), bx, by) for v in ellipse_vertices(mine)) < 30.0
    assert max(_reach(shapely.Polygon(v), bx, by) for v in ellipse_vertices(bloated)) > 60.0
