"""Planning time as committed contracts accumulate in the occupancy index (0 / 100 / 300 contracts).

Run: ``python benchmarks/planner_load.py [--contracts 300] [--period 86400] [--seed 7]``

Traffic: intents with uniform random vertiport pairs of the Washington DC airspace, departures uniform
over ``--period`` seconds (default 24 h: 12.5 flights an hour at 300 contracts), cruise speeds
uniform 13-20 m/s, all in one altitude band. Each is scheduled (30-s shifts
within 5 minutes) against the index, and its contract is committed into the index, until the target
count is reached. The contracts are *synthetic* (no BlueSky here): one OV per 60-s window along the
planned route, with ellipses every 10 s centred on the cruise-speed position, sigma along-track
15 m + 1.2 m per second into the window (the speed spread), sigma cross-track 10 m, z = 3, and the
footprint the convex hull of the window's ellipses, in the size range the ellipse OVs have (paper
Table II: ~0.045 km^2).

Probes: the same 90 requests (every pair both ways, fixed departures spread over the middle half of the
period, 15 m/s) are planned with plan() (no shifting) at each checkpoint; the table gives their median
and 90th-percentile time over all probes and the median over those that found a route, how many found
no route at that departure (NoRoute, with the time it took counted), and how many had to detour.
Every contract occupies its two vertiports for a minute or two, so the share of probes with no route
at their fixed departure grows with the flights per hour: that, not the index size, drives the time.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import shapely

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.domain.airspace import load_scenario  # noqa: E402
from app.domain.geo import ellipse_polygon  # noqa: E402
from app.domain.occupancy import OccupancyIndex, obstacles_from_contract  # noqa: E402
from app.domain.planning import NoRoute, Planner, Route, schedule  # noqa: E402
from app.domain.volumes import Contract, Ellipse, OperationalVolume  # noqa: E402

DC = ROOT / ".." / "shared" / "scenarios" / "washington-dc.geojson"
T0 = 1_767_261_600.0  # 2026-01-01T10:00:00Z
BAND = (100.0, 150.0)


def synthetic_contract(route: Route, window_s: float = 60.0, sample_s: float = 10.0) -> Contract:
    """OVs along a route (see the module docstring), local metres and POSIX seconds."""
    wp = route.waypoints
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(wp, axis=0).T))])
    heading = np.arctan2(*np.diff(wp, axis=0).T[::-1])
    ovs = []
    t = route.departure
    while t < route.arrival:
        t1 = min(t + window_s, route.arrival)
        ellipses = []
        for ts in np.arange(t, t1 + 1e-9, sample_s):
            s = float(np.interp(ts, route.eta, dist))
            x, y = np.interp(s, dist, wp[:, 0]), np.interp(s, dist, wp[:, 1])
            leg = min(int(np.searchsorted(dist, s, side="right")) - 1, len(heading) - 1)
            c, sn = np.cos(heading[leg]), np.sin(heading[leg])
            rot = np.array([[c, -sn], [sn, c]])
            sa, sc = 15.0 + 1.2 * (ts - t), 10.0
            cov = rot @ np.diag([sa**2, sc**2]) @ rot.T
            ellipses.append(Ellipse(float(ts), (float(x), float(y)), tuple(map(tuple, cov)), 3.0))
        polys = [ellipse_polygon(e.mean, e.cov_array, e.z, n=16) for e in ellipses]
        footprint = shapely.convex_hull(shapely.union_all(polys))
        ovs.append(OperationalVolume(t, t1, footprint, BAND[0], BAND[1], tuple(ellipses)))
        t = t1
    return Contract(tuple(ovs))


def probe(planner: Planner, index: OccupancyIndex, probes, exact: dict) -> dict:
    times, ok_times, fails, detours = [], [], 0, 0
    for a, b, o, d, dep in probes:
        t0 = time.perf_counter()
        try:
            r = planner.plan(o, d, dep, 15.0, occupancy=index, altitude_band=BAND)
            ok_times.append(time.perf_counter() - t0)
            if r.length_m > exact[(a, b)] + 1.0:
                detours += 1
        except NoRoute:
            fails += 1
        times.append(time.perf_counter() - t0)
    return {
        "median": statistics.median(times),
        "median_ok": statistics.median(ok_times) if ok_times else float("nan"),
        "p90": float(np.percentile(times, 90)),
        "mean": statistics.mean(times),
        "fails": fails,
        "detours": detours,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--contracts", type=int, default=300)
    ap.add_argument("--period", type=float, default=86400.0, help="length of the departure period, s")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)

    airspace = load_scenario(DC)
    planner = Planner(airspace)
    vp = airspace.vertiports
    ids = sorted(vp)
    pairs = [(a, b) for a, b in itertools.permutations(ids, 2)]
    exact = {(a, b): planner.shortest_length(vp[a].xy, vp[b].xy) for a, b in pairs}
    deps = np.linspace(T0 + 0.25 * args.period, T0 + 0.75 * args.period, len(pairs))
    probes = [
        (a, b, vp[a].xy, vp[b].xy, float(t)) for (a, b), t in zip(pairs, rng.permutation(deps), strict=True)
    ]
    for _a, _b, o, d, _ in probes:  # warm the per-goal tables so that all checkpoints compare like with like
        planner.plan(o, d, T0, 15.0)

    index = OccupancyIndex(bin_s=60.0)
    checkpoints = sorted({0, 100, args.contracts} & set(range(args.contracts + 1)))
    results = {}
    committed = attempts = rejected = 0
    sched_times: list[float] = []
    n_ovs = 0
    while True:
        if committed in checkpoints and committed not in results:
            results[committed] = probe(planner, index, probes, exact)
            results[committed]["obstacles"] = len(index)
            print(
                f"  checkpoint {committed:3d} contracts, {len(index):5d} OVs in the index: "
                f"median {results[committed]['median'] * 1000:.1f} ms",
                flush=True,
            )
        if committed >= args.contracts or attempts > 5 * args.contracts:
            break
        attempts += 1
        a, b = rng.choice(ids, size=2, replace=False)
        dep = T0 + float(rng.uniform(0, args.period))
        speed = float(rng.uniform(13.0, 20.0))
        t0 = time.perf_counter()
        try:
            route = schedule(
                planner, vp[a].xy, vp[b].xy, dep, dep + 300.0, speed, occupancy=index, altitude_band=BAND
            )
        except NoRoute:
            rejected += 1
            sched_times.append(time.perf_counter() - t0)
            continue
        sched_times.append(time.perf_counter() - t0)
        contract = synthetic_contract(route)
        n_ovs += len(contract.ovs)
        index.add(f"op-{committed}", obstacles_from_contract(f"op-{committed}", contract))
        committed += 1

    print()
    print(
        f"Planner load on {airspace.name}: {committed} contracts committed from {attempts} intents "
        f"({rejected} found no slot), {n_ovs} OVs (mean footprint "
        f"{statistics.mean(o.footprint.area for o in index.obstacles()) / 1e6:.3f} km^2), departures over "
        f"{args.period:g} s"
    )
    print(
        f"Scheduling the intents: mean {statistics.mean(sched_times) * 1000:.1f} ms, median "
        f"{statistics.median(sched_times) * 1000:.1f} ms, max {max(sched_times) * 1000:.0f} ms"
    )
    print()
    print(
        f"{'contracts':>9} {'OVs':>6} {'median ms':>9} {'p90 ms':>7} {'mean ms':>8} {'x empty':>7} "
        f"{'med ok ms':>9} {'x empty':>7} {'no route':>8} {'detoured':>8}  (of {len(probes)} probes)"
    )
    base, base_ok = results[0]["median"], results[0]["median_ok"]
    for k in sorted(results):
        r = results[k]
        print(
            f"{k:9d} {r['obstacles']:6d} {r['median'] * 1000:9.1f} {r['p90'] * 1000:7.1f} "
            f"{r['mean'] * 1000:8.1f} {r['median'] / base:7.2f} {r['median_ok'] * 1000:9.1f} "
            f"{r['median_ok'] / base_ok:7.2f} {r['fails']:8d} {r['detours']:8d}"
        )
    print(
        "(median / p90 / mean over all probes, NoRoute included; 'med ok' over the probes that found a route)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
