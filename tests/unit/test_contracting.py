"""Contract assembly, accuracy and the Monte-Carlo plan (re-injection, waypoints, settings)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely

from app.domain.contracts.accuracy import contract_accuracy
from app.domain.contracts.fitting import FitSettings, base_z
from app.domain.contracts.footprint import build_contract, ellipse_vertices
from app.domain.contracts.reinjection import allocate, draw_speeds, initial_fleet, job_rng, reinject
from app.domain.contracts.sample_fits import SPLIT_Z_RATIO, fit_cohorts, fit_pieces, fit_samples
from app.domain.contracts.simulation import (
    ARRIVED,
    FleetState,
    MonteCarloSettings,
    SimulationError,
    SimulationJob,
    Traces,
    clean_waypoints,
)
from tests.sim_helpers import FRAME, HandRoute, hand_job
from tests.timeutil import in_hours


def _kinematic_traces(n: int = 100, seconds: int = 150, seed: int = 0) -> Traces:
    """A fleet flying east along y = 0 (speeds 13-17 m/s, lateral spread, 60-s chunks), sampled at 1 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(seconds + 1, dtype=float)
    x = np.zeros((len(t), n))
    y = np.zeros((len(t), n))
    chunk = np.maximum(np.ceil(t / 60.0) - 1, 0).astype(int)
    px, py = rng.uniform(-15, 15, n), rng.uniform(-15, 15, n)
    v = rng.uniform(13, 17, n)
    for k, tk in enumerate(t):
        if k and tk % 60 == 1:  # re-centre after each chunk boundary
            px, py = px.mean() + rng.uniform(-15, 15, n), rng.uniform(-15, 15, n)
            v = rng.uniform(13, 17, n)
        if k:
            px = px + v
        x[k], y[k] = px, py * 0.98**k
    return Traces(
        t=t,
        x=x,
        y=y,
        alt=np.full(x.shape, 120.0),
        active=np.ones(x.shape, dtype=np.int64),
        tas=np.tile(v, (len(t), 1)),
        chunk=chunk,
    )


def test_footprints_contain_every_ellipse_of_their_window() -> None:
    tr = _kinematic_traces()
    fits = fit_samples(tr, 1000.0, FitSettings(), seed=1)
    c = build_contract(tr, 1000.0, fits, 60.0, 5.0)
    assert [ov.time_start for ov in c.ovs] == [1000.0, 1060.0, 1120.0]
    assert c.ovs[-1].time_end == 1150.0
    wide = build_contract(tr, 1000.0, fits, 60.0, 5.0, time_margin_s=2.0)
    assert [(ov.time_start, ov.time_end) for ov in wide.ovs] == [
        (1000.0, 1062.0),
        (1058.0, 1122.0),
        (1118.0, 1152.0),
    ]
    for ov in c.ovs:
        assert ov.ellipses and all(ov.time_start <= e.t <= ov.time_end for e in ov.ellipses)
        assert ov.footprint.is_valid
        for verts in ellipse_vertices(ov.ellipses):
            assert ov.footprint.buffer(1e-6).contains(shapely.Polygon(verts))
        for e in ov.ellipses:
            # points on the true ellipse boundary are inside the footprint
            major, minor, ang = e.semi_axes()
            th = np.linspace(0, 2 * np.pi, 90)
            u = np.column_stack([major * np.cos(th), minor * np.sin(th)])
            rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
            pts = u @ rot.T + e.mean
            assert shapely.contains_xy(ov.footprint.buffer(1e-6), pts[:, 0], pts[:, 1]).all()
        assert ov.altitude_lower_m == 115.0 and ov.altitude_upper_m == 125.0
    # windows share their boundary sample
    assert c.ovs[0].ellipses[-1].t == c.ovs[1].ellipses[0].t == 1060.0


def test_accuracy_counts_points_inside_a_valid_ov() -> None:
    tr = _kinematic_traces(seed=2)
    fits = fit_samples(tr, 0.0, FitSettings(), seed=0)
    c = build_contract(tr, 0.0, fits, 60.0, 5.0)
    assert contract_accuracy(c, tr, 0.0) == 1.0
    far = Traces(tr.t, tr.x, tr.y + 500.0, tr.alt, tr.active, tr.tas, tr.chunk)
    assert contract_accuracy(c, far, 0.0) == 0.0
    high = Traces(tr.t, tr.x, tr.y, tr.alt + 50.0, tr.active, tr.tas, tr.chunk)
    assert contract_accuracy(c, high, 0.0) == 0.0
    late = Traces(tr.t + 60.0, tr.x, tr.y, tr.alt, tr.active, tr.tas, tr.chunk)
    assert contract_accuracy(c, late, 0.0) < 0.9  # positions at the wrong time do not count


def test_fixed_seed_reproduces_the_contract_bit_for_bit() -> None:
    tr = _kinematic_traces(seed=4)
    a = build_contract(tr, 0.0, fit_samples(tr, 0.0, FitSettings(), seed=3), 60.0, 5.0)
    b = build_contract(tr, 0.0, fit_samples(tr, 0.0, FitSettings(), seed=3), 60.0, 5.0)
    assert [ov.ellipses for ov in a.ovs] == [ov.ellipses for ov in b.ovs]
    assert [ov.footprint.wkb for ov in a.ovs] == [ov.footprint.wkb for ov in b.ovs]
    c = build_contract(tr, 0.0, fit_samples(tr, 0.0, FitSettings(), seed=4), 60.0, 5.0)
    assert [ov.ellipses for ov in a.ovs] != [ov.ellipses for ov in c.ovs]


def test_allocation_keeps_the_active_waypoint_proportions() -> None:
    assert allocate([25, 71, 4], 100).tolist() == [25, 71, 4]
    assert allocate([25, 71, 4], 200).tolist() == [50, 142, 8]
    got = allocate([25, 71, 4], 50)
    assert got.sum() == 50 and got.tolist() == [13, 35, 2]  # largest remainder
    assert allocate([0, 0], 10).tolist() == [0, 0]


def test_reinjection_spawns_per_active_waypoint_group() -> None:
    job = hand_job([[0, 0], [1000, 0], [1000, 1000], [0, 1000]], reinjection_radius_m=15.0)
    rng = np.random.default_rng(0)
    # (25, 71, 4) example: 25 approaching waypoint 1, 71 waypoint 2, 4 waypoint 3 ... and 3 arrived
    xy = np.vstack(
        [
            np.column_stack([rng.uniform(900, 990, 25), rng.uniform(-5, 5, 25)]),
            np.column_stack([rng.uniform(995, 1005, 71), rng.uniform(10, 150, 71)]),
            np.column_stack([rng.uniform(950, 990, 4), rng.uniform(995, 1005, 4)]),
            np.tile([[0.0, 1000.0]], (3, 1)),
        ]
    )
    active = np.array([1] * 25 + [2] * 71 + [3] * 4 + [ARRIVED] * 3)
    state = FleetState(xy, active, np.full(103, 15.0))
    new = reinject(job, state, np.random.default_rng(1))
    groups, counts = np.unique(new.active, return_counts=True)
    assert dict(zip(groups.tolist(), counts.tolist(), strict=True)) == {ARRIVED: 3, 1: 25, 2: 71, 3: 4}
    for g in (1, 2, 3):
        centre = xy[active == g].mean(axis=0)
        spawned = new.xy[new.active == g]
        assert np.all(np.hypot(*(spawned - centre).T) <= 15.0 + 1e-9)
    # nobody starts beyond its waypoint: group 1 stays west of x = 999
    assert new.xy[new.active == 1][:, 0].max() <= 999.0 + 1e-9
    np.testing.assert_array_equal(new.xy[new.active == ARRIVED], np.tile([[0.0, 1000.0]], (3, 1)))
    lo, hi = 13.0, 17.0
    assert np.all((new.speed >= lo) & (new.speed <= hi))
    # a different fleet size keeps the proportions too
    bigger = reinject(job, state, np.random.default_rng(1), n_new=206)
    _, c2 = np.unique(bigger.active, return_counts=True)
    assert c2.tolist() == [6, 50, 142, 8]


def test_initial_fleet_and_stratified_speeds() -> None:
    job = hand_job([[0, 0], [2000, 0]], aircraft=200, initial_radius_m=30.0)
    fleet = initial_fleet(job, job_rng(job.settings))
    assert fleet.size == 200 and np.all(fleet.active == 1)
    assert np.hypot(*fleet.xy.T).max() <= 30.0
    v = draw_speeds(job, np.random.default_rng(3), 100)
    assert v.min() >= 13.0 and v.max() <= 17.0
    assert abs(v.mean() - 15.0) < 4.0 / 100  # stratified: one draw per 1/n bin
    assert np.all(np.histogram(v, bins=10, range=(13, 17))[0] == 10)
    cruise = hand_job([[0, 0], [2000, 0]], speed_mode="cruise", speed_spread_mps=0.5)
    vc = draw_speeds(cruise, np.random.default_rng(3), 50)
    assert vc.min() >= 14.5 and vc.max() <= 15.5


def test_clean_waypoints_merges_short_legs_and_collinear_points() -> None:
    wp = np.array([[0, 0], [500, 0], [1000, 0], [1000, 500], [1000, 508], [2000, 508], [2000, 508]])
    out = clean_waypoints(wp)
    legs = np.hypot(*np.diff(out, axis=0).T)
    assert legs.min() >= 20.0
    assert out.tolist() == [[0, 0], [1000, 0], [1000, 504], [2000, 508]]
    assert [500.0, 0.0] not in out.tolist()  # collinear point dropped
    with pytest.raises(SimulationError):
        clean_waypoints(np.array([[1.0, 1.0], [1.0, 1.0]]))
    with pytest.raises(SimulationError):
        clean_waypoints(np.array([[0.0, 0.0], [np.nan, 1.0]]))


def test_settings_and_route_validation() -> None:
    with pytest.raises(SimulationError):
        MonteCarloSettings(aircraft=1)
    with pytest.raises(SimulationError):
        MonteCarloSettings(speed_mode="fast")
    with pytest.raises(SimulationError):
        MonteCarloSettings(sample_s=0.7, simdt_s=0.5)
    with pytest.raises(SimulationError):
        MonteCarloSettings(initial_radius_m=-1.0)
    with pytest.raises(SimulationError):
        SimulationJob.from_route(
            HandRoute(np.array([[0.0, 0], [100, 0]]), cruise_speed_mps=0.0), FRAME, MonteCarloSettings()
        )
    acc = MonteCarloSettings(seed=5).for_accuracy()
    assert acc.seed != 5 and acc.position_noise_m > 0 and acc.speed_noise_mps > 0
    job = hand_job([[0, 0], [3000, 0], [3000, 4000]])
    assert job.length_m == pytest.approx(7000.0)
    np.testing.assert_allclose(job.waypoints_lonlat[0], [-77.03, 38.88], atol=1e-9)


DC = Path(__file__).resolve().parents[2] / ".." / "shared" / "scenarios" / "washington-dc.geojson"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--from", "4", "--to", "5", "--depart", "not-a-time"], "--depart"),
        (["--from", "4", "--to", "4", "--depart", in_hours(2)], "different"),
        (["--from", "4", "--to", "99", "--depart", in_hours(2)], "99"),
        (["--from", "4", "--to", "5", "--depart", in_hours(2), "--aircraft", "1"], "--aircraft"),
        (["--from", "4", "--to", "5", "--depart", in_hours(2), "--window", "0"], "--window"),
    ],
)
def test_contract_cli_rejects_bad_input_with_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.cli import main

    assert main(["contract", "--airspace", str(DC), *argv, "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and message in err and "\n" not in err


def test_contract_cli_rejects_a_missing_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    args = ["contract", "--airspace", str(tmp_path / "none.geojson"), "--from", "0", "--to", "1"]
    assert main([*args, "--depart", in_hours(2)]) == 2
    assert "\n" not in capsys.readouterr().err.strip()


def test_cohort_ellipses_cover_a_small_group_at_the_fleet_tip() -> None:
    # a fleet re-injected as two groups straddling a waypoint: 90 behind, 10 ahead (bimodal along x)
    rng = np.random.default_rng(0)
    t = np.arange(11, dtype=float)
    ang = np.linspace(0, 2 * np.pi, 10, endpoint=False)
    xs, ys = [], []
    for k in t:
        a = np.column_stack([rng.normal(15 * k, 20.0, 90), rng.normal(0, 4.0, 90)])
        b = np.column_stack([160 + 15 * k + 12 * np.cos(ang), 12 * np.sin(ang)])
        p = np.vstack([a, b])
        xs.append(p[:, 0])
        ys.append(p[:, 1])
    x, y = np.array(xs), np.array(ys)
    cohort = np.tile(np.array([2] * 90 + [3] * 10), (len(t), 1))
    tr = Traces(
        t, x, y, np.full(x.shape, 120.0), cohort.copy(), np.full(x.shape, 15.0), np.ones(len(t), int), cohort
    )
    fits = fit_samples(tr, 0.0, FitSettings(), seed=0)
    blocks = fit_cohorts(tr, 0.0, FitSettings(), seed=0)
    assert len(blocks) == 2 and {len(b.fits) for b in blocks} == {len(t)}
    alone = build_contract(tr, 0.0, fits, 60.0, 5.0)
    both = build_contract(tr, 0.0, fits, 60.0, 5.0, cohorts=blocks)
    assert both.ovs[0].footprint.buffer(1e-6).contains(alone.ovs[0].footprint)
    # the fleet's ellipses and each cohort's (a bloated one replaced by its pieces), all in the footprint
    per_block = [len(b.fits) - len(b.pieces) + sum(len(p) for p in b.pieces.values()) for b in blocks]
    assert len(both.ovs[0].ellipses) == len(t) + sum(per_block)
    for verts in ellipse_vertices(list(both.ovs[0].ellipses)):
        assert both.ovs[0].footprint.buffer(1e-6).contains(shapely.Polygon(verts))
    # beside the small group at the fleet's tip, 18 m off its centre (its disc is 12 m): the fleet's
    # ellipse is narrow there, the group's own ellipse (z sigma ~ 2.8 x 8.5 m) holds it
    px, py = 160 + 15 * t, np.full(len(t), 18.0)
    assert not shapely.contains_xy(alone.ovs[0].footprint, px, py).all()
    assert shapely.contains_xy(both.ovs[0].footprint, px, py).all()
    assert fit_cohorts(Traces(t, x, y, tr.alt, tr.active, tr.tas, tr.chunk), 0.0, FitSettings(), 0) == []


def test_windows_with_arrivals_hold_the_destination_pad() -> None:
    tr = _kinematic_traces(seed=6)
    active = tr.active.copy()
    active[-20:, :50] = ARRIVED  # half the fleet has arrived in the last 20 s
    tr = Traces(tr.t, tr.x, tr.y, tr.alt, active, tr.tas, tr.chunk)
    fits = fit_samples(tr, 0.0, FitSettings(), seed=0)
    pad = (2500.0, 40.0, 15.0)
    c = build_contract(tr, 0.0, fits, 60.0, 5.0, arrival=pad)
    disc = shapely.Point(2500.0, 40.0).buffer(15.0, quad_segs=16)
    assert c.ovs[-1].footprint.buffer(1e-6).contains(disc)
    assert not c.ovs[0].footprint.intersects(disc)  # only windows with arrivals


def _bent_traces(n: int = 100, samples: int = 4) -> Traces:
    """A thin fleet (1-m lateral noise) along y = 0 whose head has turned north at x = 0, at 15 m/s."""
    rng = np.random.default_rng(5)
    s = np.sort(rng.uniform(-110.0, 10.0, n))
    lat = rng.normal(0.0, 1.0, n)
    x, y = [], []
    for k in range(samples):
        sk = s + 15.0 * k
        x.append(np.where(sk < 0, sk, lat))
        y.append(np.where(sk < 0, lat, sk))
    x, y = np.array(x), np.array(y)
    return Traces(
        t=np.arange(samples, dtype=float),
        x=x,
        y=y,
        alt=np.full(x.shape, 120.0),
        active=np.ones(x.shape, dtype=np.int64),
        tas=np.full(x.shape, 15.0),
        chunk=np.zeros(samples, dtype=np.int64),
    )


def test_bent_fleets_are_covered_by_pieces_not_one_bloated_ellipse() -> None:
    tr = _bent_traces(samples=1)
    fits = fit_samples(tr, 0.0, FitSettings(), seed=0)
    pieces = fit_pieces(tr, 0.0, fits, FitSettings(), seed=0)
    assert fits[0].ellipse.z > SPLIT_Z_RATIO * base_z(0.995)  # the bend bloats the fleet's ellipse
    assert list(pieces) == [0] and 2 <= len(pieces[0]) <= 4
    one = build_contract(tr, 0.0, fits, 60.0, 5.0).ovs[0]
    split = build_contract(tr, 0.0, fits, 60.0, 5.0, pieces=pieces).ovs[0]
    assert split.footprint.area < 0.5 * one.footprint.area  # measured: 1500 m2 against 4800 m2
    route = shapely.LineString([(-200.0, 0.0), (0.0, 0.0), (0.0, 200.0)])
    far = shapely.distance(route, shapely.points(np.asarray(split.footprint.exterior.coords))).max()
    one_far = shapely.distance(route, shapely.points(np.asarray(one.footprint.exterior.coords))).max()
    assert far < 20.0 and one_far > 100.0  # measured: 11 m against 128 m
    assert shapely.covers(split.footprint, shapely.points(tr.x.ravel(), tr.y.ravel())).all()
    # several samples, some split: the sweep pads the others; every position and ellipse is covered
    tr = _bent_traces(samples=4)
    fits = fit_samples(tr, 0.0, FitSettings(), seed=0)
    pieces = fit_pieces(tr, 0.0, fits, FitSettings(), seed=0)
    assert 0 in pieces and len(pieces) < len(tr.t)
    ov = build_contract(tr, 0.0, fits, 60.0, 5.0, pieces=pieces).ovs[0]
    assert len(ov.ellipses) == len(tr.t) - len(pieces) + sum(len(p) for p in pieces.values())
    assert shapely.covers(ov.footprint, shapely.points(tr.x.ravel(), tr.y.ravel())).all()
    for e in ov.ellipses:
        assert ov.footprint.buffer(1e-6).covers(shapely.Polygon(ellipse_vertices([e])[0]))
    # a straight fleet is never split
    straight = _kinematic_traces(seconds=20)
    fits = fit_samples(straight, 0.0, FitSettings(), seed=0)
    assert fit_pieces(straight, 0.0, fits, FitSettings(), 0) == {}
