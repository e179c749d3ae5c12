"""Table II of the paper, reproduced: ellipse OV contracts vs the DryVR-style reachtube, plus accuracy.

    python benchmarks/ov_table.py [--aircraft 100] [--seed 0] [--inclusion 0.995]

For the paper's five DC routes (planned by our A*, cruise 15 m/s, departure an hour ahead) it
prints, side by side from one run: the end-to-end contract time with a warm BlueSky worker
(simulate + fit, N aircraft), the number of 60-s OVs, the mean OV footprint (km2) and footprint per km
of route, for our ellipse OVs and for the reachtube baseline fitted to the same traces, the accuracy
of both against a fresh fleet (independent seed, added position and speed noise), and the paper's
Table II values. Then the batched throughput: all five contracts from one BlueSky run.

The paper's own code, run on this machine by the lead, took 69.5 s on 4-5 and 79.8 s on 0-9, with
mean areas 0.0436 and 0.0452 km2 (quoted, not re-run here).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
ROUTES = [("0", "2"), ("6", "4"), ("4", "5"), ("8", "1"), ("0", "9")]
# The paper's Table II: time (s) ours / DryVR, number of OVs ours / DryVR, mean area km2 ours / DryVR.
PAPER = {
    "0-2": (88.01, 424.51, 15, 27, 0.045, 0.032),
    "6-4": (86.04, 498.43, 16, 28, 0.045, 0.028),
    "4-5": (49.19, 286.61, 11, 20, 0.043, 0.055),
    "8-1": (67.53, 320.56, 13, 23, 0.044, 0.057),
    "0-9": (50.62, 302.76, 12, 21, 0.044, 0.037),
}
PAPER_CODE_HERE = {"4-5": (69.5, 0.0436), "0-9": (79.8, 0.0452)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--aircraft", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--inclusion", type=float, default=0.995)
    ap.add_argument("--repeat", type=int, default=2, help="runs per route; the fastest is reported")
    args = ap.parse_args()

    from app.adapters.bluesky import BlueSkySimulator
    from app.domain.airspace import load_scenario
    from app.domain.contracting import contract_accuracy, generate_contract, generate_contracts
    from app.domain.planning import Planner
    from app.domain.reachtube import reachtube_contract
    from app.domain.simulation import MonteCarloSettings, SimulationJob

    airspace = load_scenario(DC)
    frame = airspace.frame
    planner = Planner(airspace)
    departure = float(int(time.time() // 3600) * 3600 + 3600)  # an hour ahead (POSIX s)
    routes = {}
    for a, b in ROUTES:
        routes[f"{a}-{b}"] = planner.plan(airspace.vertiport(a).xy, airspace.vertiport(b).xy, departure, 15.0)
    settings = MonteCarloSettings(aircraft=args.aircraft, seed=args.seed)

    t0 = time.perf_counter()
    with BlueSkySimulator(processes=1) as sim:
        sim.wait_ready()
        init_s = time.perf_counter() - t0
        # warm-up: one short run (first-use imports and caches in the worker)
        generate_contract(routes["4-5"], frame, sim, MonteCarloSettings(aircraft=10, max_duration_s=60.0))

        rows = []
        results = {}
        for name, route in routes.items():
            best = None
            for _ in range(max(1, args.repeat)):
                c0 = time.process_time()
                t1 = time.perf_counter()
                res = generate_contract(
                    route, frame, sim, settings, inclusion=args.inclusion, keep_traces=True
                )
                wall = time.perf_counter() - t1
                cpu = sim.last_cpu_s + time.process_time() - c0  # worker CPU + this process's CPU
                if best is not None:
                    assert [o.ellipses for o in res.contract.ovs] == [
                        o.ellipses for o in best[0].contract.ovs
                    ]
                if best is None or wall < best[1]:
                    best = (res, wall, cpu)
            res, wall, cpu = best
            t2 = time.perf_counter()
            tube, _ = reachtube_contract(res.traces, route.departure, 60.0)
            tube_fit = time.perf_counter() - t2
            results[name] = (res, tube, wall, tube_fit, cpu)

        # the accuracy fleets of all five routes in one run
        acc_jobs = [SimulationJob.from_route(r, frame, settings.for_accuracy()) for r in routes.values()]
        t3 = time.perf_counter()
        acc_traces = sim.simulate(acc_jobs)
        acc_sim = time.perf_counter() - t3

        # batched throughput: the five contracts from one BlueSky run
        c4 = time.process_time()
        t4 = time.perf_counter()
        batch = generate_contracts(list(routes.values()), frame, sim, settings, inclusion=args.inclusion)
        batch_s = time.perf_counter() - t4
        batch_cpu = sim.last_cpu_s + time.process_time() - c4
        load = os.getloadavg()[0]

    print(f"BlueSky worker start (init once): {init_s:.1f} s; N = {args.aircraft}, AMZN, seed {args.seed}, ")
    print(
        f"x = {args.inclusion}, 60-s OVs, re-injection disc {settings.reinjection_radius_m:.0f} m, "
        f"departure disc {settings.initial_radius_m:.0f} m, speeds 13-17 m/s, simdt {settings.simdt_s} s"
    )
    print()
    head = (
        f"{'route':>5} {'km':>6} | {'time s':>6} {'cpu s':>5} {'sim':>5} {'fit':>5} {'tube fit':>8} | "
        f"{'OVs':>3} {'tube':>4} | {'km2':>6} {'tube km2':>8} {'km2/km':>6} {'tube':>6} | "
        f"{'acc %':>7} {'tube %':>7} || "
        f"{'paper s':>7} {'DryVR s':>7} {'OVs':>3} {'DryVR':>5} {'km2':>5} {'DryVR':>5}"
    )
    print(head)
    print("-" * len(head))
    speedups = []
    for i, (name, route) in enumerate(routes.items()):
        res, tube, wall, tube_fit, cpu = results[name]
        acc = contract_accuracy(res.contract, acc_traces[i], route.departure)
        tube_acc = contract_accuracy(tube, acc_traces[i], route.departure)
        km = route.length_m / 1000.0
        ours_km2 = res.contract.mean_area_m2() / 1e6
        tube_km2 = tube.mean_area_m2() / 1e6
        total_ours = sum(ov.footprint.area for ov in res.contract.ovs) / 1e6 / km
        total_tube = sum(ov.footprint.area for ov in tube.ovs) / 1e6 / km
        p = PAPER[name]
        rows.append((name, wall, ours_km2, acc))
        print(
            f"{name:>5} {km:6.2f} | {res.seconds['total']:6.2f} {cpu:5.2f} {res.seconds['simulate']:5.2f} "
            f"{res.seconds['fit']:5.2f} {tube_fit:8.2f} | {len(res.contract.ovs):3d} {len(tube.ovs):4d} | "
            f"{ours_km2:6.4f} {tube_km2:8.4f} {total_ours:6.4f} {total_tube:6.4f} | {100 * acc:7.3f} "
            f"{100 * tube_acc:7.3f} || {p[0]:7.2f} {p[1]:7.2f} {p[2]:3d} {p[3]:5d} {p[4]:5.3f} {p[5]:5.3f}"
        )
        if name in PAPER_CODE_HERE:
            speedups.append((name, PAPER_CODE_HERE[name][0] / res.seconds["total"], PAPER_CODE_HERE[name]))
    print()
    print(f"accuracy fleets (5 routes, one run): {acc_sim:.2f} s")
    for name, ratio, (secs, area) in speedups:
        res = results[name][0]
        print(
            f"route {name}: paper's code here {secs:.1f} s / {area:.4f} km2 -> ours "
            f"{res.seconds['total']:.2f} s / {res.contract.mean_area_m2() / 1e6:.4f} km2 "
            f"= {ratio:.1f}x faster"
        )
    last_traces = max(r.seconds["simulate"] for r in batch)
    print(
        f"batched: {len(batch)} contracts in {batch_s:.2f} s from one BlueSky run = "
        f"{len(batch) / batch_s:.2f} contracts/s per worker (last traces after {last_traces:.2f} s; fits "
        f"{sum(r.seconds['fit'] for r in batch):.2f} s, overlapping the run); "
        f"CPU {batch_cpu:.2f} s = {len(batch) / batch_cpu:.2f} contracts per CPU-second"
    )
    same = all(
        [ov.ellipses for ov in b.contract.ovs] == [ov.ellipses for ov in results[n][0].contract.ovs]
        for b, n in zip(batch, routes, strict=True)
    )
    print(f"batched contracts identical to the single runs: {same}")
    print(
        f"load average at the end: {load:.1f} on {os.cpu_count()} cores (time = wall clock, best of "
        f"{args.repeat}; cpu = BlueSky worker CPU + fitting CPU)"
    )
    worst = max(r[1] for r in rows)
    mean_area = sum(r[2] for r in rows) / len(rows)
    print(f"worst single-contract wall time {worst:.2f} s; mean area {mean_area:.4f} km2")
    return 0


if __name__ == "__main__":
    sys.exit(main())
