"""Contracts in batches against contracts one at a time, side by side: throughput and inclusion.

    python benchmarks/batch_contracts.py [--contracts 16] [--batch 8 [16 ...]] [--seed 0]
        [--airspace metro|dc|PATH] [--code PATH]

On the metro map (``--airspace metro``, the default when ``scenarios/metro.geojson`` exists; ``dc`` the
DC map; or a scenario file) ``--contracts`` intents between random vertiport pairs more than 3 km
apart, cruise 18-30 m/s, departing an hour ahead, are planned with the service's windowed planner and
their corridors; then the service's contract of each (``MC_*`` / ``PLANNING_*`` defaults, seed
``--seed + k``, clipped to its corridor, as the worker makes it) is generated with one BlueSky process:

* **unbatched**: one contract after another, each flown alone (the worker with ``WORKER_BATCH_SIZE=1``);
* **batched**, for each ``--batch`` B: ``2 x B`` threads (the worker's concurrency) through the worker's
  :class:`~app.adapters.batching.BatchingSimulator` (B contracts per BlueSky run). The threads are
  warmed first (one frame conversion each way on each, as the worker's long-lived job threads are:
  pyproj builds its transformers per thread on first use, ~11 ms each way); ``--cold-threads``
  measures fresh threads instead.

Each row gives wall time and contracts/s (simulation and fitting, no database: one worker, its
BlueSky process beside it), the CPU seconds of the BlueSky process and of this one (fitting, clipping,
batching threads) and contracts per CPU second (what the load on a shared machine does not change),
whether each contract is identical to its unbatched twin (every OV's footprint and ellipses), corridor
refusals (the commit check's corridor test) and inclusion: one independent continuous fleet per
contract of its flight model (the accuracy test of ``benchmarks/ov_table.py``), flown once in one run,
scored against every row's contract.

``--code PATH`` also runs the same measurement with the ``app`` package of another checkout (e.g. main)
on the same seeds, in a subprocess, and prints its rows beside these with the ratios. The machine's
load average is printed (it is shared).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CODE = Path(os.environ.get("BATCH_CONTRACTS_CODE", str(REPO))).resolve()  # whose ``app`` is measured
sys.path.insert(0, str(CODE))

METRO = REPO / "scenarios" / "metro.geojson"
DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
MAPS = {"metro": METRO, "dc": DC}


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


def airspace_path(name: str) -> Path:
    """``metro``, ``dc`` or a scenario file."""
    return MAPS.get(name, Path(name)).resolve()


def plan_flights(airspace, st, contracts: int, seed: int):
    """(name, route, corridor, seed) of ``contracts`` intents between vertiports > 3 km apart."""
    from app.domain.planning import NoRoute, Planner, PlannerParams

    pl = st.planning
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
    rng = np.random.default_rng(seed)
    ports = sorted(airspace.vertiports)
    pairs = [
        (a, b)
        for a, b in itertools.permutations(ports, 2)
        if np.hypot(*np.subtract(airspace.vertiport(a).xy, airspace.vertiport(b).xy)) > 3000.0
    ]
    rng.shuffle(pairs)
    flights = []
    for a, b in pairs:
        if len(flights) == contracts:
            break
        speed = float(rng.uniform(18.0, 30.0))
        try:
            route = planner.plan(airspace.vertiport(a).xy, airspace.vertiport(b).xy, departure, speed)
        except NoRoute:
            continue
        flights.append((f"{a}-{b}", route, planner.corridor("op", route, band), seed + len(flights)))
    return flights, band


def warm_threads(pool: ThreadPoolExecutor, threads: int, frame) -> None:
    """Run one frame conversion each way on every thread of ``pool`` (``threads`` of them), as the
    worker's long-lived job threads have: pyproj builds a transformer per thread on first use (~11 ms
    each way), which a fresh pool would otherwise pay inside the measurement (~1.4 s for 64 threads)."""
    gate = threading.Barrier(threads)

    def warm(_: int) -> None:
        gate.wait()
        frame.to_local(frame.lon0, frame.lat0)
        frame.to_wgs84(0.0, 0.0)

    list(pool.map(warm, range(threads)))


def measure(args) -> dict:
    """Every row of the table (module docstring) for this process's ``app``, as plain data."""
    from app.adapters.batching import BatchingSimulator
    from app.adapters.bluesky import BlueSkySimulator
    from app.domain.airspace import load_scenario
    from app.domain.contracts.accuracy import continuous_settings, contract_accuracy
    from app.domain.contracts.assembly import generate_contract
    from app.domain.contracts.check import corridor_violations
    from app.domain.contracts.simulation import SimulationJob
    from app.services.operations.monte_carlo import default_contract_mode
    from app.settings import load_settings

    st = load_settings()
    airspace = load_scenario(airspace_path(args.airspace))
    flights, band = plan_flights(airspace, st, args.contracts, args.seed)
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
    runs = []  # (name, results, wall s, BlueSky CPU s, this process's CPU s, contracts per run)
    with BlueSkySimulator(processes=1) as raw:
        raw.wait_ready()
        bluesky = CpuCounting(raw)
        t0, c0 = time.perf_counter(), time.process_time()
        alone = [make(bluesky, k) for k in range(n)]
        runs.append(
            (
                "unbatched (one at a time)",
                alone,
                time.perf_counter() - t0,
                bluesky.take(),
                time.process_time() - c0,
                [1] * n,
            )
        )
        for b in args.batch:
            batching = BatchingSimulator(bluesky, max_batch=b, window_s=st.worker.batch_window_s)
            with ThreadPoolExecutor(2 * b) as pool:
                if not args.cold_threads:
                    warm_threads(pool, 2 * b, airspace.frame)
                t0, c0 = time.perf_counter(), time.process_time()
                batched = list(pool.map(lambda k, sim=batching: make(sim, k), range(n)))
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            batching.close()
            runs.append(
                (
                    f"batched ({b} per run, {2 * b} threads)",
                    batched,
                    wall,
                    bluesky.take(),
                    cpu,
                    batching.sizes,
                )
            )
        acc_jobs = [
            SimulationJob.from_route(
                route, airspace.frame, continuous_settings(res.contract.flight_model, modes[k].settings)
            )
            for k, ((_, route, _, _), res) in enumerate(zip(flights, alone, strict=True))
        ]
        acc_traces = raw.simulate(acc_jobs)
    load1 = os.getloadavg()

    def same(a, b) -> bool:
        return len(a.contract.ovs) == len(b.contract.ovs) and all(
            x.footprint.equals_exact(y.footprint, 0.0)
            and [(e.mean, e.cov, e.z) for e in x.ellipses] == [(e.mean, e.cov, e.z) for e in y.ellipses]
            for x, y in zip(a.contract.ovs, b.contract.ovs, strict=True)
        )

    rows = []
    for name, results, wall, sim_cpu, cpu, sizes in runs:
        incl = [
            contract_accuracy(r.contract, tr, float(f[1].departure))
            for r, tr, f in zip(results, acc_traces, flights, strict=True)
        ]
        refused = sum(
            any(
                v.kind.startswith("outside_corridor")
                for v in corridor_violations(r.contract, f[2], margin_m=m.fit.footprint_margin_m)
            )
            for r, f, m in zip(results, flights, modes, strict=True)
        )
        rows.append(
            {
                "name": name,
                "contracts": n,
                "wall_s": wall,
                "bluesky_cpu_s": sim_cpu,
                "fit_cpu_s": cpu,
                "incl_mean": statistics.fmean(incl),
                "incl_min": min(incl),
                "refused": refused,
                "identical": None if results is alone else sum(map(same, alone, results)),
                "sizes": sizes,
                "ovs": sum(len(r.contract.ovs) for r in results),
            }
        )
    speeds = [f[1].cruise_speed_mps for f in flights]
    lengths = [f[1].length_m / 1000.0 for f in flights]
    return {
        "code": str(CODE),
        "map": airspace_path(args.airspace).name,
        "n": n,
        "lengths_km": [min(lengths), statistics.fmean(lengths), max(lengths)],
        "speeds": [min(speeds), max(speeds)],
        "aircraft": modes[0].settings.aircraft,
        "seeds": [args.seed, args.seed + n - 1],
        "load": [load0[0], load1[0]],
        "rows": rows,
        "threads_alive": threading.active_count(),
    }


def _code_name(res: dict) -> str:
    return "this tree" if Path(res["code"]) == REPO else Path(res["code"]).name


def render(results: list[dict]) -> None:
    """The table: every row of every measured code, then the ratios of the first code over the others."""
    r0 = results[0]
    lo, mean, hi = r0["lengths_km"]
    print(
        f"{r0['n']} service contracts on {r0['map']}: routes {lo:.1f}-{hi:.1f} km (mean {mean:.1f}), cruise "
        f"{r0['speeds'][0]:.0f}-{r0['speeds'][1]:.0f} m/s, {r0['aircraft']} aircraft each, seeds "
        f"{r0['seeds'][0]}-{r0['seeds'][1]}; one BlueSky process; code: "
        + ", ".join(f"{_code_name(r)} ({r['code']})" for r in results)
    )
    for r in results:
        print(f"load average ({_code_name(r)}) before {r['load'][0]:.2f}, after {r['load'][1]:.2f} (2 cores)")
    print()
    print(
        "| code | | contracts | wall s | contracts/s (wall) | CPU s: BlueSky | CPU s: fit etc. "
        "| contracts per CPU s | CPU ms per contract: BlueSky / fit | incl % mean | incl % min "
        "| corridor refusals | identical | runs (contracts each) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        for row in r["rows"]:
            n = row["contracts"]
            ident = "-" if row["identical"] is None else row["identical"]
            sizes = row["sizes"]
            runs = f"{len(sizes)} ({sizes[0]})" if len(set(sizes)) == 1 else f"{len(sizes)} {sizes}"
            print(
                f"| {_code_name(r)} | {row['name']} | {n} | {row['wall_s']:.1f} | {n / row['wall_s']:.2f} "
                f"| {row['bluesky_cpu_s']:.1f} | {row['fit_cpu_s']:.1f} "
                f"| {n / (row['bluesky_cpu_s'] + row['fit_cpu_s']):.2f} "
                f"| {1000 * row['bluesky_cpu_s'] / n:.0f} / {1000 * row['fit_cpu_s'] / n:.0f} "
                f"| {100 * row['incl_mean']:.2f} | {100 * row['incl_min']:.2f} | {row['refused']} "
                f"| {ident}/{n} | {runs} |"
            )
    for other in results[1:]:
        print()
        print(f"ratios, {_code_name(r0)} / {_code_name(other)} (same seeds, same rows):")
        print()
        print(
            "| | contracts/s (wall) | contracts per CPU s | BlueSky CPU (ratio) | fit CPU (ratio) "
            "| incl % mean (diff) |"
        )
        print("|---|---|---|---|---|---|")
        theirs = {row["name"]: row for row in other["rows"]}
        for row in r0["rows"]:
            o = theirs.get(row["name"])
            if o is None:
                continue
            cps = (o["bluesky_cpu_s"] + o["fit_cpu_s"]) / (row["bluesky_cpu_s"] + row["fit_cpu_s"])
            print(
                f"| {row['name']} | {o['wall_s'] / row['wall_s']:.2f}x | {cps:.2f}x "
                f"| {row['bluesky_cpu_s'] / o['bluesky_cpu_s']:.2f} "
                f"| {row['fit_cpu_s'] / o['fit_cpu_s']:.2f} "
                f"| {100 * (row['incl_mean'] - o['incl_mean']):+.2f} |"
            )
    print()
    print(
        "CPU s: BlueSky = the simulator process's CPU time; fit etc. = this process's (fitting, clipping,"
        " batching threads). contracts/s (wall) is one worker's (its BlueSky process and its fitting"
        " threads on the machine's 2 cores): on a shared machine it follows the load; contracts per CPU s"
        " does not."
    )
    print(f"threads alive at the end: {r0['threads_alive']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--contracts", type=int, default=16)
    ap.add_argument(
        "--batch", type=int, nargs="+", default=[8], help="contracts per BlueSky run (WORKER_BATCH_SIZE)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--airspace", "--map", default="metro" if METRO.exists() else "dc", help="metro, dc or a file"
    )
    ap.add_argument("--code", type=Path, default=None, help="also measure the app package of this checkout")
    ap.add_argument("--json", action="store_true", help="print the measurement as JSON (for --code)")
    ap.add_argument(
        "--cold-threads",
        action="store_true",
        help="batched rows on fresh threads (each pays its pyproj transformers inside the measurement)",
    )
    args = ap.parse_args()
    results = [measure(args)]
    if args.json:
        print(json.dumps(results[0]))
        return 0
    if args.code is not None:
        cmd = [
            sys.executable,
            __file__,
            "--json",
            "--contracts",
            str(args.contracts),
            "--seed",
            str(args.seed),
            "--airspace",
            str(airspace_path(args.airspace)),
            "--batch",
            *map(str, args.batch),
            *(["--cold-threads"] if args.cold_threads else []),
        ]
        env = {
            **os.environ,
            "BATCH_CONTRACTS_CODE": str(args.code.resolve()),
            "PYTHONPATH": str(args.code.resolve()),
        }
        out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True, cwd=args.code).stdout
        results.append(json.loads(out.strip().splitlines()[-1]))
    render(results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
