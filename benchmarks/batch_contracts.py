"""Contracts in batches against contracts one at a time, side by side: throughput and inclusion.

    python benchmarks/batch_contracts.py [--contracts 16] [--batch 8] [--seed 0] [--map PATH]

On the metro map (``scenarios/metro.geojson`` when it exists, else the DC map) ``--contracts`` intents
between random vertiport pairs more than 3 km apart, cruise 18-30 m/s, departing an hour ahead, are
planned with the service's windowed planner and their corridors; then the service's contract of each
(``MC_*`` / ``PLANNING_*`` defaults, seed ``--seed + k``, clipped to its corridor, as the worker makes
it) is generated twice with one BlueSky process:

* **unbatched**: one contract after another, each flown alone (the worker with ``WORKER_BATCH_SIZE=1``);
* **batched**: ``2 x --batch`` threads (the worker's concurrency) through the worker's
  :class:`~app.adapters.batching.BatchingSimulator` (``--batch`` contracts per BlueSky run).

Both columns give wall time and contracts/s (simulation and fitting, no database), whether each
contract is identical to its unbatched twin (every OV's footprint and ellipses), corridor refusals (the
commit check's corridor test) and inclusion: one independent continuous fleet per contract of its flight
model (the accuracy test of ``benchmarks/ov_table.py``), flown once in one run, scored against both
contracts. The machine's load average is printed (it is shared).
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

METRO = REPO / "scenarios" / "metro.geojson"
DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"


class CpuCounting:
    """A simulator that adds up the BlueSky process's CPU seconds of every run (``take`` resets)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.cpu_s = 0.0

    def simulate(self, jobs):
        return [tr for _, tr in sorted(self.simulate_iter(jobs), key=lambda kv: kv[0])]

    def simulate_iter(self, jobs):
        yield from self.inner.simulate_iter(jobs)
        self.cpu_s += self.inner.last_cpu_s

    def take(self) -> float:
        out, self.cpu_s = self.cpu_s, 0.0
        return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--contracts", type=int, default=16)
    ap.add_argument("--batch", type=int, default=8, help="contracts per BlueSky run (WORKER_BATCH_SIZE)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--map", type=Path, default=METRO if METRO.exists() else DC)
    args = ap.parse_args()

    from app.adapters.batching import BatchingSimulator
    from app.adapters.bluesky import BlueSkySimulator
    from app.domain.airspace import load_scenario
    from app.domain.contracts.accuracy import continuous_settings, contract_accuracy
    from app.domain.contracts.assembly import generate_contract
    from app.domain.contracts.check import corridor_violations
    from app.domain.contracts.simulation import SimulationJob
    from app.domain.planning import NoRoute, Planner, PlannerParams
    from app.services.operations.monte_carlo import default_contract_mode
    from app.settings import load_settings

    st = load_settings()
    pl = st.planning
    airspace = load_scenario(args.map)
    params = PlannerParams(
        clearance_m=50.0,
        separation_m=pl.reservation_width_m,
        speed_uncertainty_mps=pl.speed_uncertainty_mps,
        along_track_tolerance_m=pl.along_track_tolerance_m,
        window_s=pl.window_s,
        window_margin_s=pl.window_margin_s,
        arrival_tail_s=pl.arrival_tail_s,
    )
    planner = Planner(airspace, params)
    band = (pl.altitude_lower_m, pl.altitude_upper_m)
    departure = float(int(time.time() // 3600) * 3600 + 3600)
    rng = np.random.default_rng(args.seed)
    ports = sorted(airspace.vertiports)
    pairs = [
        (a, b)
        for a, b in itertools.permutations(ports, 2)
        if np.hypot(*np.subtract(airspace.vertiport(a).xy, airspace.vertiport(b).xy)) > 3000.0
    ]
    rng.shuffle(pairs)
    flights = []
    for a, b in pairs:
        if len(flights) == args.contracts:
            break
        speed = float(rng.uniform(18.0, 30.0))
        try:
            route = planner.plan(airspace.vertiport(a).xy, airspace.vertiport(b).xy, departure, speed)
        except NoRoute:
            continue
        flights.append((f"{a}-{b}", route, planner.corridor("op", route, band), args.seed + len(flights)))
    modes = [default_contract_mode(st, seed) for *_, seed in flights]

    def make(sim, k):
        _, route, corridor, _ = flights[k]
        mode = modes[k]
        return generate_contract(
            route,
            airspace.frame,
            sim,
            mode.settings,
            window_s=mode.window_s,
            fit_settings=mode.fit,
            altitude_band=band,
            until=max(p.time_end for p in corridor),
            corridor=corridor,
            along_track_tolerance_m=mode.along_track_tolerance_m,
        )

    load0 = os.getloadavg()
    n = len(flights)
    with BlueSkySimulator(processes=1) as raw:
        raw.wait_ready()
        bluesky = CpuCounting(raw)
        t0, c0 = time.perf_counter(), time.process_time()
        alone = [make(bluesky, k) for k in range(n)]
        alone_s, alone_cpu, alone_sim = time.perf_counter() - t0, time.process_time() - c0, bluesky.take()

        batching = BatchingSimulator(bluesky, max_batch=args.batch, window_s=st.worker.batch_window_s)
        t0, c0 = time.perf_counter(), time.process_time()
        with ThreadPoolExecutor(2 * args.batch) as pool:
            batched = list(pool.map(lambda k: make(batching, k), range(n)))
        batched_s, batched_cpu, batched_sim = (
            time.perf_counter() - t0,
            time.process_time() - c0,
            bluesky.take(),
        )
        batching.close()

        acc_jobs = [
            SimulationJob.from_route(
                route, airspace.frame, continuous_settings(res.contract.flight_model, modes[k].settings)
            )
            for k, ((_, route, _, _), res) in enumerate(zip(flights, alone, strict=True))
        ]
        acc_traces = raw.simulate(acc_jobs)
    load1 = os.getloadavg()

    def column(results):
        incl = [
            contract_accuracy(r.contract, tr, float(f[1].departure))
            for r, tr, f in zip(results, acc_traces, flights, strict=True)
        ]
        refused = sum(
            bool(
                [
                    v
                    for v in corridor_violations(r.contract, f[2], margin_m=m.fit.footprint_margin_m)
                    if v.kind.startswith("outside_corridor")
                ]
            )
            for r, f, m in zip(results, flights, modes, strict=True)
        )
        return incl, refused

    def same(a, b) -> bool:
        return len(a.contract.ovs) == len(b.contract.ovs) and all(
            x.footprint.equals_exact(y.footprint, 0.0)
            and [(e.mean, e.cov, e.z) for e in x.ellipses] == [(e.mean, e.cov, e.z) for e in y.ellipses]
            for x, y in zip(a.contract.ovs, b.contract.ovs, strict=True)
        )

    identical = sum(same(a, b) for a, b in zip(alone, batched, strict=True))
    speeds = [f[1].cruise_speed_mps for f in flights]
    lengths = [f[1].length_m / 1000.0 for f in flights]
    print(
        f"{n} service contracts on {args.map.name}: routes {min(lengths):.1f}-{max(lengths):.1f} km, "
        f"cruise {min(speeds):.0f}-{max(speeds):.0f} m/s, {modes[0].settings.aircraft} aircraft each, "
        f"seeds {args.seed}-{args.seed + n - 1}; one BlueSky process"
    )
    print(f"load average before {load0[0]:.2f}, after {load1[0]:.2f} (2 cores, shared machine)")
    print()
    print(
        "| | contracts | wall s | contracts/s | CPU s: BlueSky | CPU s: fit etc. | contracts per CPU s "
        "| incl % mean | incl % min | corridor refusals | identical |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, results, secs, sim_cpu, cpu in (
        ("unbatched (one at a time)", alone, alone_s, alone_sim, alone_cpu),
        (
            f"batched ({args.batch} per run, {2 * args.batch} threads)",
            batched,
            batched_s,
            batched_sim,
            batched_cpu,
        ),
    ):
        incl, refused = column(results)
        print(
            f"| {name} | {n} | {secs:.1f} | {n / secs:.2f} | {sim_cpu:.1f} | {cpu:.1f} | "
            f"{n / (sim_cpu + cpu):.2f} | {100 * statistics.fmean(incl):.2f} | "
            f"{100 * min(incl):.2f} | {refused} | {identical if results is batched else '-'}/{n} |"
        )
    print()
    print(
        "CPU s: BlueSky = the simulator process's CPU time; fit etc. = this process's (fitting, clipping,"
        " batching threads). On a shared machine wall time follows the load; contracts per CPU s does not."
    )
    sizes = batching.sizes
    print()
    print(f"shared runs: {len(sizes)} (contracts per run: {sizes})")
    print(f"threads alive at the end: {threading.active_count()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
