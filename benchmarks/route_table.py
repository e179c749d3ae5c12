"""The paper's Table I on the Washington DC airspace: our planner, the paper's A*, a reference optimum, RRTs.

Run: ``python benchmarks/route_table.py [--rrt-runs 5] [--rrt-time 1.0] [--no-rrt]``

Columns (lengths km, times as stated):
  pDir / direct the paper's direct distance / ours between the vertiports
  paper A*/RRT  the paper's Table I (A* length and time on a 2020 MacBook Pro, RRT length)
  ours          our A* route (improved variant, visibility heuristic, default parameters), clearance 50 m
  ref           the optimality reference: the shortest length among the same buffered NFZs from
                pyvisgraph (app/verification/optimum.py), code that is not the planner's
  ratio         ours / ref
  vis/ref       the planner's own visibility-graph length (Planner.shortest_length) / ref - 1
  pA*           the paper's A* (PlannerParams.paper(): arc successors only, g-based merge, no rope
                pull, extreme-vertex heuristic omega 1.2): length, ratio to ref, warm ms
  cold / warm   planning time in ms: cold = first plan to that goal (builds the goal's distance table),
                warm = median of 5 further plans
  EV            the paper's extreme-vertex heuristic (omega 1.2) in our A*: length and warm ms
  RRT*/RRTC     OMPL RRT* (runs until --rrt-time) and RRTConnect (first path found): mean length and
                mean time over --rrt-runs seeded runs, in the same free space, no simplification
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.domain.airspace import load_scenario  # noqa: E402
from app.domain.planning import NoRoute, Planner, PlannerParams  # noqa: E402

DC = ROOT / ".." / "shared" / "scenarios" / "washington-dc.geojson"
PAPER = {  # route: (direct km, A* km, A* s, RRT km, RRT s)
    ("0", "2"): (10.01, 12.39, 10.04, 14.83, 1.86),
    ("6", "4"): (12.48, 13.04, 7.08, 23.98, 6.74),
    ("4", "5"): (8.39, 9.06, 3.89, 12.11, 1.28),
    ("8", "1"): (9.48, 10.79, 13.08, 13.73, 1.90),
    ("0", "9"): (9.19, 9.88, 3.07, 13.43, 1.61),
}
PAPER_ASTAR_HERE_MEAN_S = 3.6  # the issue: the paper's A* takes 1.4-6.2 s (mean 3.6 s) on this machine
SPEED = 15.0
DEPART = float(int(time.time() // 3600) * 3600 + 3600)  # an hour ahead (POSIX s)


def timed_plan(planner: Planner, o, d, warm_runs: int = 5):
    planner.clear_goal_cache()
    cold = planner.plan(o, d, DEPART, SPEED)
    warm = []
    for _ in range(warm_runs):
        r = planner.plan(o, d, DEPART, SPEED)
        warm.append(r.seconds)
    return cold, statistics.median(warm)


def rrt_stats(planner: Planner, o, d, kind: str, runs: int, limit: float):
    from app.domain.planning.rrt import rrt_plan

    lengths, times, fails = [], [], 0
    for seed in range(1, runs + 1):
        res = rrt_plan(planner.geom, o, d, kind, time_limit_s=limit, seed=seed)
        if res is None:
            fails += 1
            continue
        lengths.append(res.length_m)
        times.append(res.seconds)
    if not lengths:
        return "  fail", "     -"
    tag = f"{statistics.mean(lengths) / 1000:6.2f}" + ("*" if fails else " ")
    return tag, f"{statistics.mean(times):6.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rrt-runs", type=int, default=5)
    ap.add_argument("--rrt-time", type=float, default=1.0, help="RRT* planning time and RRTConnect limit, s")
    ap.add_argument("--no-rrt", action="store_true")
    args = ap.parse_args()

    airspace = load_scenario(DC)
    t0 = time.perf_counter()
    planner = Planner(airspace)
    build = time.perf_counter() - t0
    ev = Planner(airspace, PlannerParams(heuristic="extreme_vertex", omega=1.2))
    paper = Planner(airspace, PlannerParams.paper())
    g = planner.geom
    from app.verification.optimum import ReferenceOptimum

    t1 = time.perf_counter()
    ref = ReferenceOptimum(g.obstacles, g.free)
    ref_build = time.perf_counter() - t1
    ref_cache: dict = {}

    def ref_length(o, d) -> float | None:
        """The reference length, or None where its path leaves the free space (it knows no bounds)."""
        key = (tuple(o), tuple(d))
        if key not in ref_cache:
            path = ref.path(o, d)
            ref_cache[key] = path.length_m if path.inside_free else None
        return ref_cache[key]

    print(
        f"Airspace {airspace.name}: {len(airspace.nfzs)} NFZs, {len(airspace.vertiports)} vertiports, "
        f"clearance {planner.params.clearance_m:g} m (buffer {g.buffer_m:.2f} m), cruise {SPEED:g} m/s"
    )
    print(
        f"Planner build (buffers, free space, visibility graph): {build * 1000:.0f} ms; "
        f"{len(g.corner_xy)} corners, {g.graph_edges} visibility edges"
    )
    print(f"Reference (pyvisgraph) build on the same buffered NFZs: {ref_build:.1f} s")
    p = planner.params
    print(
        f"A* parameters: r {p.step_m:g} m, alpha {p.arc_angle_deg:g} deg, {p.branches} branches, merge "
        f"{p.merge_radius_m:g} m, heuristic {p.heuristic}"
    )
    vp = airspace.vertiports
    have_rrt = not args.no_rrt
    if have_rrt:
        try:
            import ompl  # noqa: F401
        except ImportError as exc:
            print(f"OMPL not importable ({exc}); RRT columns skipped. pip install '.[rrt]'")
            have_rrt = False

    print()
    print("Table I (km, s) - paper beside ours")
    hdr = (
        f"{'route':>5} {'pDir':>5} {'direct':>6} | {'paper':>6} {'pap. s':>6} {'pRRT':>6} | {'ours':>6} "
        f"{'ref':>6} {'ratio':>6} {'vis/ref':>7} {'cold':>6} {'warm':>6} {'exp':>4} | {'EV':>6} {'EVrat':>6} "
        f"{'EV ms':>7} | {'pA*':>6} {'pA*rat':>6} {'pA* ms':>7}"
    )
    if have_rrt:
        hdr += f" | {'RRT*':>7} {'RRT* s':>6} {'RRTC':>7} {'RRTC s':>6}"
    print(hdr)
    print("-" * len(hdr))
    five_warm = []
    five_paper: list[float] = []
    for (a, b), (pd, pa, pat, prr, _prt) in PAPER.items():
        o, d = vp[a].xy, vp[b].xy
        cold, warm = timed_plan(planner, o, d)
        five_warm.append(warm)
        vis = planner.shortest_length(o, d)
        exact = ref_length(o, d) or math.nan
        direct = math.dist(o, d)
        try:
            evc, evw = timed_plan(ev, o, d, warm_runs=3)
            ev_cols = f"{evc.length_m / 1000:6.2f} {evc.length_m / exact:6.3f} {evw * 1000:7.1f}"
        except NoRoute:
            ev_cols = f"{'fail':>6} {'-':>6} {'-':>7}"
        try:
            pac, paw = timed_plan(paper, o, d, warm_runs=3)
            pa_cols = f"{pac.length_m / 1000:6.2f} {pac.length_m / exact:6.3f} {paw * 1000:7.1f}"
            five_paper.append(paw)
        except NoRoute:
            pa_cols = f"{'fail':>6} {'-':>6} {'-':>7}"
        line = (
            f"{a + '-' + b:>5} {pd:5.2f} {direct / 1000:6.2f} | {pa:6.2f} {pat:6.2f} {prr:6.2f} | "
            f"{cold.length_m / 1000:6.2f} {exact / 1000:6.2f} {cold.length_m / exact:6.3f} "
            f"{vis / exact - 1:7.0e} {cold.seconds * 1000:6.1f} {warm * 1000:6.1f} {cold.expanded:4d} | "
            f"{ev_cols} | {pa_cols}"
        )
        if have_rrt:
            s_len, s_t = rrt_stats(planner, o, d, "rrtstar", args.rrt_runs, args.rrt_time)
            c_len, c_t = rrt_stats(planner, o, d, "rrtconnect", args.rrt_runs, args.rrt_time)
            line += f" | {s_len} {s_t} {c_len} {c_t}"
        print(line, flush=True)
    print("(times: ours and EV in ms; paper and RRT in s; * = some RRT runs found no path in time)")
    mean5 = statistics.mean(five_warm)
    paper_mean = statistics.mean(v[2] for v in PAPER.values())
    if five_paper:
        print(
            f"Five routes, side by side: the paper's A* (our implementation) mean warm "
            f"{statistics.mean(five_paper) * 1000:.1f} ms / our improved A* {mean5 * 1000:.1f} ms = "
            f"{statistics.mean(five_paper) / mean5:.1f}x"
        )
    print(
        f"Five routes: our mean warm time {mean5 * 1000:.1f} ms; vs the paper's code on this machine "
        f"(the issue's constant, mean {PAPER_ASTAR_HERE_MEAN_S:g} s, not re-run here): "
        f"{PAPER_ASTAR_HERE_MEAN_S / mean5:.0f}x; vs the paper's Table I mean ({paper_mean:.2f} s, its "
        f"own machine): {paper_mean / mean5:.0f}x"
    )

    print()
    print("All 45 pairs: improved A* (both heuristics) and the paper's A* (ratios vs ref where it has one)")
    print(
        f"{'heuristic':>15} {'solved':>6} {'max ratio':>9} {'mean ratio':>10} {'mean cold':>9} "
        f"{'mean warm':>9} {'med warm':>8} {'max warm':>8} {'mean exp':>8}"
    )
    worst_vis = 0.0
    outside: set = set()
    for name, pl in (("visibility", planner), ("extreme_vertex", ev), ("paper A*", paper)):
        ratios, colds, warms, exps, solved = [], [], [], [], 0
        for a, b in itertools.combinations(sorted(vp), 2):
            o, d = vp[a].xy, vp[b].xy
            try:
                cold, warm = timed_plan(pl, o, d, warm_runs=3)
            except NoRoute:
                continue
            solved += 1
            best = ref_length(o, d)
            if best is not None:
                worst_vis = max(worst_vis, abs(planner.shortest_length(o, d) / best - 1.0))
            else:
                outside.add((a, b))
            if best is not None:
                ratios.append(cold.length_m / best)
            colds.append(cold.seconds)
            warms.append(warm)
            exps.append(cold.expanded)
        print(
            f"{name:>15} {solved:>3}/45 {max(ratios):9.4f} {statistics.mean(ratios):10.4f} "
            f"{statistics.mean(colds) * 1000:9.1f} {statistics.mean(warms) * 1000:9.1f} "
            f"{statistics.median(warms) * 1000:8.1f} {max(warms) * 1000:8.1f} {statistics.mean(exps):8.1f}",
            flush=True,
        )
    print(
        f"planner's own visibility-graph length vs the reference: worst |vis/ref - 1| = {worst_vis:.1e} over "
        f"{45 - len(outside)} pairs; {len(outside)} pair(s) without a reference (its path, which knows no "
        f"bounds, left the airspace): {sorted(outside)}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
