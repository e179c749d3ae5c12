"""DryVR-style reachtube baseline: the learnt discrepancy bounds the traces it was learnt from."""

from __future__ import annotations

import numpy as np
import shapely

from app.domain.contracts.accuracy import contract_accuracy
from app.domain.contracts.fitting import FitSettings
from app.domain.contracts.footprint import build_contract
from app.domain.contracts.reachtube import (
    Discrepancy,
    _upper_envelope,
    dryvr_contract,
    dryvr_segment,
    fit_discrepancy,
    reachtube_boxes,
    reachtube_contract,
)
from app.domain.contracts.sample_fits import fit_samples
from app.domain.contracts.simulation import ARRIVED, Traces


def _traces(seed: int = 0, n: int = 60, seconds: int = 130, angle: float = 0.0) -> Traces:
    """Chunks of 60 s: a fleet spawned in a 15-m disc around its centroid flying at 13-17 m/s."""
    rng = np.random.default_rng(seed)
    t = np.arange(seconds + 1, dtype=float)
    u = np.array([np.cos(angle), np.sin(angle)])
    p = np.zeros((len(t), n, 2))
    cur = rng.uniform(-15, 15, (n, 2))
    v = rng.uniform(13, 17, n)
    for k in range(len(t)):
        if k and t[k] % 60 == 1:
            cur = cur.mean(axis=0) + rng.uniform(-10, 10, (n, 2))
            v = rng.uniform(13, 17, n)
        if k:
            cur = cur + v[:, None] * u
        p[k] = cur
    active = np.ones((len(t), n), dtype=np.int64)
    active[-5:, :3] = ARRIVED
    return Traces(
        t=t,
        x=p[:, :, 0],
        y=p[:, :, 1],
        alt=np.full((len(t), n), 100.0),
        active=active,
        tas=np.tile(v, (len(t), 1)),
        chunk=np.maximum(np.ceil(t / 60.0) - 1, 0).astype(int),
    )


def test_discrepancy_is_monotone_and_bounds_the_drift() -> None:
    tr = _traces()
    d = fit_discrepancy(tr)
    assert d(0.0) == 0.0
    assert np.all(np.diff(d.drift_m) >= 0)
    # speeds differ by at most 4 m/s, so the drift from the reference stays below 4 m/s * tau
    assert d(59.0) <= 4.0 * 59.0 + 1e-9
    assert d(59.0) > 1.0 * 59.0  # and it sees the speed spread
    assert float(d(100.0)) >= float(d(59.0))  # extrapolation never shrinks


def test_reachtube_contains_its_own_traces() -> None:
    tr = _traces(seed=3, angle=0.7)
    boxes = reachtube_boxes(tr, fit_discrepancy(tr))
    assert np.all(boxes[:, 0][:, None] <= tr.x) and np.all(tr.x <= boxes[:, 2][:, None])
    assert np.all(boxes[:, 1][:, None] <= tr.y) and np.all(tr.y <= boxes[:, 3][:, None])
    contract, _ = reachtube_contract(tr, 0.0, 60.0)
    assert contract_accuracy(contract, tr, 0.0) == 1.0
    assert [ov.time_start for ov in contract.ovs] == [0.0, 60.0, 120.0]
    assert all(isinstance(ov.footprint, shapely.Polygon) and ov.footprint.is_valid for ov in contract.ovs)


def test_ellipse_ovs_are_tighter_than_the_reachtube_on_a_diagonal_leg() -> None:
    tr = _traces(seed=5, angle=np.pi / 4)
    ours = build_contract(tr, 0.0, fit_samples(tr, 0.0, FitSettings(), seed=0), 60.0, 5.0)
    tube, _ = reachtube_contract(tr, 0.0, 60.0)
    assert len(ours.ovs) == len(tube.ovs)
    assert ours.mean_area_m2() < tube.mean_area_m2()


def test_degenerate_discrepancy_without_flying_traces() -> None:
    tr = _traces(seconds=10)
    parked = Traces(tr.t, tr.x, tr.y, tr.alt, np.full(tr.active.shape, ARRIVED), tr.tas, tr.chunk)
    d = fit_discrepancy(parked)
    assert isinstance(d, Discrepancy) and float(d(30.0)) == 0.0
    contract, _ = reachtube_contract(parked, 0.0)
    assert len(contract.ovs) == 1


def test_dryvr_envelope_bounds_every_pair_and_the_tube_holds_its_traces() -> None:
    tr = _traces(angle=0.6)
    contract, segs = dryvr_contract(tr, 0.0, 60.0)
    assert len(segs) == 3 and len(contract.ovs) == 3
    for s in segs:
        assert s.df.shape == (len(s.rows), 3)
        # the tube holds every training trace (x, y) at every sample of its chunk
        who = np.flatnonzero(tr.flying[s.rows[0]])
        px, py = tr.x[s.rows][:, who], tr.y[s.rows][:, who]
        assert np.all(np.abs(px - s.center[:, :1]) <= s.df[:, :1] + 1e-6)
        assert np.all(np.abs(py - s.center[:, 1:2]) <= s.df[:, 1:2] + 1e-6)
        np.testing.assert_allclose(s.df[0, :2], s.radii[:2])  # starts as the initial set
    assert contract_accuracy(contract, tr, 0.0) == 1.0


def test_dryvr_speed_spread_grows_the_tube_linearly_not_from_initial_ratios() -> None:
    # two dimensions of state drift apart only through the speed: d(t) = |dv| t; a ratio to the initial
    # *position* distance alone would explode, DryVR's normalised state distance includes the speed
    t = np.arange(61, dtype=float)
    v = np.linspace(13.0, 17.0, 20)
    p0 = np.linspace(-1.0, 1.0, 20)
    states = np.stack([p0[None, :] + v[None, :] * t[:, None], np.zeros((61, 20)), np.tile(v, (61, 1))], -1)
    seg = dryvr_segment(np.arange(61), states, t)
    spread = np.ptp(states[:, :, 0], axis=1)
    assert np.all(seg.df[:, 0] >= spread / 2.0 - 1e-6)
    assert seg.df[-1, 0] < 10 * spread[-1]  # bounded: no kilometre boxes from tiny initial distances


def test_upper_envelope_is_concave_and_above_its_points() -> None:
    tt = np.arange(10, dtype=float)
    y = np.array([0.0, 2.0, 1.0, 3.0, 2.5, 2.0, 4.0, 1.0, 0.0, 0.5])
    env = _upper_envelope(tt, y)
    assert np.all(env >= y - 1e-12) and np.all(np.diff(env, 2) <= 1e-12)
