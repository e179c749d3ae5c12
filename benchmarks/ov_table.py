"""Table II of the paper, side by side: every contract mode against a continuous flight of its model.

    python benchmarks/ov_table.py [--seeds 1,2,3] [--routes 0-2,6-4,4-5,8-1,0-9] [--no-timing]

For the paper's five DC routes (planned by our A*, cruise 15 m/s, departure an hour ahead) and each
seed, each mode's contract is generated with BlueSky and its accuracy measured the same way: an
independent fleet of the mode's *flight model* (the contract's promise) flies the route
**continuously** (another seed, no re-injection, no teleport; schedule keeping only where the model
assumes it) and "incl %" is the share of its 1-Hz positions inside a valid OV.

Modes (app/domain/contracts/modes.py; every model sentence below is printed from the parameters used):

* paper: the paper's rules as they are (group-centroid re-injection every 60 s);
* sound: the same promise, made with the resampling re-injection and progress-group ellipses;
* service: the service's default model (read from app.settings defaults: MC_* and PLANNING_*);
* DryVR: DryVR as published (app/domain/contracts/reachtube.py: dryvr_contract) on the paper mode's own
traces,
  with the same 60-s windows, checked against the paper model's continuous fleet; "DryVR@paper" uses
  windows of (flight time / the paper's DryVR OV count), the paper's OV length for DryVR.

The sound mode's settings were chosen on seed 0 of route 4-5 (docs/experiments.md); the table reports
the seeds given (default 1, 2, 3), not seed 0. Areas: mean OV footprint, km2. The paper's Table II:
ellipse OVs 0.043-0.045 km2 (60-s OVs), DryVR 0.028-0.057 km2; the paper reports no continuous-flight
inclusion. Targets (issue 13): service >= 99.5 % on all five routes; sound >= 99.5 % on all five with
mean area <= 3x the paper's 0.043 km2 = 0.129 km2.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
ROUTES = ["0-2", "6-4", "4-5", "8-1", "0-9"]
# The paper's Table II: time (s) ours / DryVR, number of OVs ours / DryVR, mean area km2 ours / DryVR.
PAPER = {
    "0-2": (88.01, 424.51, 15, 27, 0.045, 0.032),
    "6-4": (86.04, 498.43, 16, 28, 0.045, 0.028),
    "4-5": (49.19, 286.61, 11, 20, 0.043, 0.055),
    "8-1": (67.53, 320.56, 13, 23, 0.044, 0.057),
    "0-9": (50.62, 302.76, 12, 21, 0.044, 0.037),
}
PAPER_AREA_KM2 = 0.043  # issue 13: the paper's mean area per 60-s OV
# The paper's own code, run on this machine by the lead (issue text; quoted, not re-run here).
PAPER_CODE_HERE = {"4-5": (69.5, 0.0436), "0-9": (79.8, 0.0452)}


def service_mode_from_settings(seed: int):
    """The service's contract mode for an intent that overrides nothing (what the worker flies)."""
    from app.services.operations.monte_carlo import default_contract_mode
    from app.settings import load_settings

    return default_contract_mode(load_settings(), seed)


def mode_sentence(mode) -> str:
    """How a mode makes its contract, from its own parameters."""
    s, f = mode.settings, mode.fit
    lo, hi = s.speed_bounds(15.0)
    how = {
        "groups": f"re-injected every {s.chunk_s:g} s in {s.reinjection_radius_m:g}-m discs around the "
        "active-waypoint group centroids",
        "resample": f"re-injected every {s.chunk_s:g} s by resampling its own states (each aircraft keeps "
        f"its position, jittered in a {s.reinjection_radius_m:g}-m disc, and its speed)",
        "none": "flown continuously",
    }[s.reinjection]
    anchor = ", anchored on the schedule" if s.anchored else ""
    shape = (
        f"ellipses of progress groups of {mode.group_size} aircraft"
        if mode.group_size
        else "fleet ellipses (bends: halves)"
    )
    return (
        f"{mode.name}: Monte-Carlo of {s.aircraft} {s.aircraft_type} at {lo:g}-{hi:g} m/s from a "
        f"{s.initial_radius_m:g}-m disc, {how}{anchor}; {shape}, x = {f.inclusion:g}, {mode.window_s:g}-s "
        f"OVs (+-{f.time_margin_s:g} s), footprint margin {f.footprint_margin_m:g} m"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3", help="seeds to report (sound settings chosen on seed 0)")
    ap.add_argument("--routes", default=",".join(ROUTES))
    ap.add_argument("--no-timing", action="store_true", help="skip the single-contract timing lines")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    names = [r for r in args.routes.split(",") if r.strip()]

    from app.adapters.bluesky import BlueSkySimulator
    from app.domain.airspace import load_scenario
    from app.domain.contracts.accuracy import continuous_settings, contract_accuracy
    from app.domain.contracts.assembly import generate_contract, generate_contracts
    from app.domain.contracts.modes import paper_mode, sound_mode
    from app.domain.contracts.reachtube import dryvr_contract
    from app.domain.contracts.simulation import SimulationJob
    from app.domain.planning import Planner

    airspace = load_scenario(DC)
    frame = airspace.frame
    planner = Planner(airspace)
    departure = float(int(time.time() // 3600) * 3600 + 3600)  # an hour ahead (POSIX s)
    routes = {}
    for name in names:
        a, b = name.split("-")
        routes[name] = planner.plan(airspace.vertiport(a).xy, airspace.vertiport(b).xy, departure, 15.0)
    rl = list(routes.values())

    makers = {"paper": paper_mode, "sound": sound_mode, "service": service_mode_from_settings}
    print("Contract modes (each row's model is the promise its accuracy fleet flies):")
    for m in makers.values():
        mode = m(seed=0)
        print(f"  {mode_sentence(mode)}")
        print(f"    promise: {mode.model(15.0).describe()}")
    print("  DryVR: DryVR (global discrepancy, piecewise exponential) on the paper mode's traces, 60-s OVs")
    print("Accuracy fleet: same N as the mode, plain uniform draws, one speed each for the whole flight,")
    print("no re-injection, no teleport; schedule keeping (proportional, tau 10 s) only if the model has it.")
    print()

    rows: dict[tuple[str, int], dict[str, tuple[float, float, int]]] = {}
    run_s: dict[str, list[float]] = {m: [] for m in makers}
    t_start = time.perf_counter()
    with BlueSkySimulator(processes=1) as sim:
        sim.wait_ready()
        for seed in seeds:
            for mname, maker in makers.items():
                mode = maker(seed=seed)
                t0 = time.perf_counter()
                res = generate_contracts(
                    rl,
                    frame,
                    sim,
                    mode.settings,
                    window_s=mode.window_s,
                    fit_settings=mode.fit,
                    check_accuracy=True,
                    keep_traces=mname == "paper",
                    along_track_tolerance_m=mode.along_track_tolerance_m,
                    group_size=mode.group_size,
                    flight_model=mode.model(15.0),
                )
                run_s[mname].append(time.perf_counter() - t0)
                for name, route, r in zip(routes, rl, res, strict=True):
                    c = r.contract
                    rows.setdefault((name, seed), {})[mname] = (
                        r.accuracy,
                        c.mean_area_m2() / 1e6,
                        len(c.ovs),
                    )
                    if mname == "paper":
                        tube, _ = dryvr_contract(r.traces, route.departure, 60.0)
                        acc = contract_accuracy(tube, r.accuracy_traces, route.departure)
                        rows[(name, seed)]["dryvr"] = (acc, tube.mean_area_m2() / 1e6, len(tube.ovs))
                        w = (r.traces.t[-1]) / PAPER[name][3]
                        tube2, _ = dryvr_contract(r.traces, route.departure, float(w))
                        acc2 = contract_accuracy(tube2, r.accuracy_traces, route.departure)
                        rows[(name, seed)]["dryvr_p"] = (acc2, tube2.mean_area_m2() / 1e6, len(tube2.ovs))
                print(
                    f"  seed {seed} {mname}: 5 contracts + 5 accuracy fleets in {run_s[mname][-1]:.1f} s",
                    flush=True,
                )

        timing = []
        if not args.no_timing:
            paper = paper_mode(seed=0)
            generate_contract(rl[0], frame, sim, replace(paper.settings, aircraft=10, max_duration_s=60.0))
            for name in ("4-5", "0-9"):
                if name not in routes:
                    continue
                best = None
                for _ in range(2):
                    r = generate_contract(routes[name], frame, sim, paper.settings, fit_settings=paper.fit)
                    if best is None or r.seconds["total"] < best.seconds["total"]:
                        best = r
                timing.append((name, best))
        # an extra check that the accuracy fleet is the model's: its speeds span the model's range
        sound = sound_mode(seed=seeds[0])
        acc_job = SimulationJob.from_route(
            rl[0], frame, continuous_settings(sound.model(15.0), sound.settings)
        )
        (acc_tr,) = sim.simulate([acc_job])
    print()

    cols = [
        ("paper", "paper"),
        ("sound", "sound"),
        ("service", "service"),
        ("dryvr", "DryVR"),
        ("dryvr_p", "DryVR@paper"),
    ]
    head = f"{'route':>5} {'seed':>4} |"
    for _, label in cols:
        head += f" {label + ' incl%':>17} {'km2':>6} {'OVs':>3} |"
    head += f"| {'paper km2':>9} {'OVs':>3} {'DryVR km2':>9} {'OVs':>3}"
    print("Table II, continuous-flight inclusion (incl %) and mean OV area (km2), beside the paper")
    print(head)
    print("-" * len(head))
    for name in routes:
        for seed in seeds:
            r = rows[(name, seed)]
            line = f"{name:>5} {seed:>4} |"
            for key, _ in cols:
                acc, area, n = r[key]
                line += f" {100 * acc:17.3f} {area:6.4f} {n:3d} |"
            p = PAPER[name]
            line += f"| {p[4]:9.3f} {p[2]:3d} {p[5]:9.3f} {p[3]:3d}"
            print(line)
    print()
    print(f"{'mode':>11} | {'min incl %':>10} {'mean incl %':>11} | {'mean km2':>8} {'x paper':>7} | target")
    for key, label in cols:
        accs = [rows[(n, s)][key][0] for n in routes for s in seeds]
        areas = [rows[(n, s)][key][1] for n in routes for s in seeds]
        target = {
            "sound": f">= 99.5 % all routes, <= {3 * PAPER_AREA_KM2:.3f} km2: "
            + ("met" if min(accs) >= 0.995 and statistics.mean(areas) <= 3 * PAPER_AREA_KM2 else "NOT met"),
            "service": ">= 99.5 % all routes: " + ("met" if min(accs) >= 0.995 else "NOT met"),
        }.get(key, "-")
        print(
            f"{label:>11} | {100 * min(accs):10.3f} {100 * statistics.mean(accs):11.3f} | "
            f"{statistics.mean(areas):8.4f} {statistics.mean(areas) / PAPER_AREA_KM2:7.2f} | {target}"
        )
    print(
        f"(x paper = mean area / the paper's {PAPER_AREA_KM2} km2 per 60-s OV; service OVs are "
        f"{service_mode_from_settings(0).window_s:g}-s windows, so their areas are per shorter OV)"
    )
    v = acc_tr.tas[acc_tr.flying & (acc_tr.t > 5.0)[:, None]]
    print(f"accuracy fleet check (sound, {names[0]}): flown speeds {v.min():.2f}-{v.max():.2f} m/s")
    for m, ts in run_s.items():
        print(f"BlueSky + fitting wall time per seed, {m}: {statistics.mean(ts):.1f} s (contracts + fleets)")
    for name, r in timing:
        secs, area = PAPER_CODE_HERE[name]
        print(
            f"route {name} (paper mode, N = 100, no accuracy fleet, best of 2): {r.seconds['total']:.2f} s, "
            f"{r.contract.mean_area_m2() / 1e6:.4f} km2; the paper's code on this machine (issue constant, "
            f"not re-run): {secs} s -> {secs / r.seconds['total']:.0f}x "
            f"({secs} s / our {r.seconds['total']:.2f} s)"
        )
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"total wall time {time.perf_counter() - t_start:.0f} s; load average {load} (shared machine)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
