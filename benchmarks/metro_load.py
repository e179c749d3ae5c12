"""Plan time against a filling metro airspace: 0 / 300 / 1000 / 3000 live flights (in process, no service).

Run: ``python benchmarks/metro_load.py [--checkpoints 0,300,1000,3000] [--probes 40] [--rate 2.78]``

Traffic as in ``benchmarks/metro_day.py``, on a simulated clock: intents arrive at ``--rate`` a second
between random vertiport pairs of ``scenarios/metro.geojson`` more than 3 km apart, departures 3-12
minutes ahead in a 5-minute window, cruise 18-30 m/s, the service's planner settings (10-s corridor
windows, 54-m corridor half-width). Each is scheduled (``schedule()``, as ``POST /operations`` does)
against the index and, if planned, holds its provisional corridor (one obstacle per 10-s window, as the
service stores it), with a Gaussian at each piece's centre (sigma 15 m, standing in for the accepted
contracts' ellipses) until it has landed. A flight is *live* from its planning to its latest arrival.

At each checkpoint (that many live flights) the same ``--probes`` requests (fixed pairs, speeds and
departure offsets from the simulated now) are scheduled and not committed; the table gives their
schedule() time p50 / p95 / max and how many found a route.

``--static-load`` builds the load fast: each loading intent takes its static shortest route at its
earliest departure (``Planner.plan`` without occupancy), so the loaded flights are not deconflicted
among themselves: a denser, harder airspace than the service would accept, for probing at thousands
of live flights in minutes instead of hours.

``--save DIR`` writes each checkpoint's state (obstacles, clock) to DIR; ``--states DIR`` probes saved
states instead of loading traffic (so that two checkouts probe identical airspaces: run it with
``--code OTHER_CHECKOUT`` to import ``app`` from there). ``--profile N`` prints the cProfile top N of
the probes at the last checkpoint. ``--set FIELD=VALUE`` overrides a planner setting (e.g.
``--set quick_weight=1.5``).

``--layers 1,4`` runs once per altitude-layer count (``PLANNING_ALTITUDE_LAYERS``: each flight, loaded
or probed, in its layer by course, the climb band within ``--vicinity`` metres of its vertiports, as
:mod:`app.domain.layers`; 1: the whole band) with the same seed and probes, and prints them side by
side. With several counts, ``--save`` / ``--states`` use DIR/layers-L.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import pickle
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
METRO = ROOT / "scenarios" / "metro.geojson"
PADS_NOTE = ", pads scheduled (90-s movements, at the places the scenario spreads them)"
# the simulated clock starts at the next whole hour from now (the planner never reads the wall clock)
T0 = (math.floor(time.time() / 3600.0) + 1) * 3600.0
BAND = (60.0, 120.0)
FOOTPRINT_MARGIN_M = 3.0  # the service's PLANNING_FOOTPRINT_MARGIN_M (the layers' slack)


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) if xs else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoints", default="0,300,1000,3000")
    ap.add_argument("--probes", type=int, default=40)
    ap.add_argument("--rate", type=float, default=2.78, help="intents a second (simulated)")
    ap.add_argument("--seed", type=int, default=22)
    ap.add_argument("--save", help="write each checkpoint's state to this directory")
    ap.add_argument("--states", help="probe the states saved in this directory (no traffic)")
    ap.add_argument("--code", help="import app from this checkout instead of this one")
    ap.add_argument("--profile", type=int, default=0, help="cProfile top N at the last checkpoint")
    ap.add_argument("--routes", action="store_true", help="print each probe's departure and length")
    ap.add_argument("--static-load", action="store_true", help="load with static routes (not deconflicted)")
    ap.add_argument(
        "--set", action="append", default=[], metavar="FIELD=VALUE", help="override a PlannerParams field"
    )
    ap.add_argument("--layers", default="1", help="altitude-layer counts to run, e.g. 1,4")
    ap.add_argument("--pads", action="store_true", help="schedule vertiport pads (their places if spread)")
    ap.add_argument("--vicinity", type=float, default=1000.0, help="layers' vertiport vicinity, metres")
    args = ap.parse_args()
    layer_counts = [int(x) for x in args.layers.split(",")]
    sys.path.insert(0, str(Path(args.code).resolve() if args.code else ROOT))

    from app.domain.airspace import load_scenario
    from app.domain.occupancy import Obstacle4D, OccupancyIndex
    from app.domain.planning import NoRoute, Planner, PlannerParams, schedule

    airspace = load_scenario(METRO)
    params = PlannerParams(
        separation_m=54.0,
        along_track_tolerance_m=30.0,
        window_s=10.0,
        window_margin_s=2.0,
        arrival_tail_s=5.0,
        **{k: type(getattr(PlannerParams, k))(v) for k, v in (kv.split("=", 1) for kv in args.set)},
    )
    planner = Planner(airspace, params)
    vp = airspace.vertiports

    def bands_of(a: str, b: str, layers: int):  # None: one band (and no import from an older checkout)
        if layers <= 1:
            return None
        from app.domain.layers import flight_bands

        return flight_bands(BAND, layers, vp[a].xy, vp[b].xy, args.vicinity, slack_m=FOOTPRINT_MARGIN_M)

    ids = sorted(vp)
    far = [(a, b) for a in ids for b in ids if a != b and math.dist(vp[a].xy, vp[b].xy) > 3000.0]

    def request(r: np.random.Generator) -> tuple[str, str, float, float]:
        a, b = far[int(r.integers(len(far)))]
        return a, b, float(r.uniform(180.0, 720.0)), float(r.uniform(18.0, 30.0))

    prng = np.random.default_rng(args.seed + 1)
    probes = [request(prng) for _ in range(args.probes)]
    checkpoints = sorted(int(c) for c in args.checkpoints.split(","))

    book = None
    if args.pads:
        from app.domain.pads import PadBook, PadSpec

        book = PadBook({v.id: PadSpec(v.pads, 90.0, v.pad_positions) for v in vp.values()})

    def plan_one(a: str, b: str, dep: float, v: float, index: OccupancyIndex, extra: dict):
        """schedule() as POST /operations calls it: with the pad gate and chooser under --pads."""
        pad_args: dict = {}
        if book is not None:
            from app.domain.pads import PadChooser, PadGate

            p = planner.params
            from app.domain.planning.route import EtaBand

            eta_band = EtaBand(v, p.speed_uncertainty_mps, p.along_track_tolerance_m)

            def eta(origin):
                length = planner.shortest_length(origin, vp[b].xy)
                return float(eta_band.earliest(length)), float(eta_band.latest(length))

            free = planner.place_test(index, BAND, extra.get("layers"))
            pad_args = {
                "gate": PadGate(book, a, b),
                "endpoints": PadChooser(
                    book, a, b, (vp[a].xy, vp[b].xy), free, eta, p.window_s + p.window_margin_s
                ),
            }
        return schedule(
            planner, vp[a].xy, vp[b].xy, dep, dep + 300.0, v, occupancy=index, altitude_band=BAND,
            **extra, **pad_args,
        )  # fmt: skip

    def book_slots(owner: str, a: str, b: str, route) -> None:
        if book is not None:
            ends = (tuple(route.waypoints[0]), tuple(route.waypoints[-1]))
            band = (float(route.eta_early[-1]), float(route.eta_late[-1]))
            slots = book.assign(owner, a, b, route.departure, band, None, ends)
            assert not isinstance(slots, str), slots  # the gate saw the same book
            book.add(slots)

    def with_gauss(obs: list[Obstacle4D]) -> list[Obstacle4D]:
        out = []
        for o in obs:
            c = o.footprint.centroid
            out.append(
                Obstacle4D(
                    o.owner, o.footprint, o.time_start, o.time_end, o.altitude_lower_m,
                    o.altitude_upper_m, (c.x, c.y), ((225.0, 0.0), (0.0, 225.0)),
                )
            )  # fmt: skip
        return out

    def run_probes(index: OccupancyIndex, now: float, layers: int) -> dict:
        times, cpu, found, routes = [], [], 0, []
        reasons: list[str] = []
        for a, b, lead, v in probes:
            dep = now + lead
            extra = {"layers": bands_of(a, b, layers)} if layers > 1 else {}
            c = time.process_time()
            t = time.perf_counter()
            try:
                r = plan_one(a, b, dep, v, index, extra)
                found += 1
                routes.append(f"{r.departure - now:.0f}s/{r.length_m:.1f}m")
            except NoRoute as exc:
                routes.append("none")
                reasons.append(exc.reason)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        if args.routes:
            print("    routes (departure after now / length):", " ".join(routes))
            for why in reasons:
                print("    no route:", why)
        return {
            "p50": pct(times, 50),
            "p95": pct(times, 95),
            "max": max(times),
            "cpu50": pct(cpu, 50),
            "cpu95": pct(cpu, 95),
            "found": found,
        }

    for a, b, _, _ in probes:  # warm the per-goal tables, so that every checkpoint compares like with like
        planner.plan(vp[a].xy, vp[b].xy, T0, 20.0)

    results: dict[int, dict[int, dict]] = {}  # layer count -> checkpoint -> figures
    loads: dict[int, dict] = {}

    def checkpoint(
        n: int, index: OccupancyIndex, now: float, live: int, layers: int, save: str | None
    ) -> None:
        prof = cProfile.Profile() if args.profile and n == checkpoints[-1] else None
        if prof:
            prof.enable()
        r = run_probes(index, now, layers)
        if prof:
            prof.disable()
        r.update(live=live, obstacles=len(index))
        results.setdefault(layers, {})[n] = r
        print(
            f"  L={layers} {live:5d} live, {len(index):7d} obstacles: p50 {r['p50'] * 1e3:7.1f} ms, "
            f"p95 {r['p95'] * 1e3:7.1f} ms (CPU p50 {r['cpu50'] * 1e3:.1f}, p95 {r['cpu95'] * 1e3:.1f} ms), "
            f"{r['found']}/{len(probes)} found",
            flush=True,
        )
        if prof:
            pstats.Stats(prof).sort_stats("cumulative").print_stats(args.profile)
        if save:
            Path(save).mkdir(parents=True, exist_ok=True)
            with open(Path(save) / f"state-{n}.pkl", "wb") as f:
                slots = [sl for o in index.owners() for sl in book.of(o)] if book is not None else []
                pickle.dump({"now": now, "live": live, "obstacles": index.obstacles(), "slots": slots}, f)

    def run(layers: int) -> None:
        """Load (or read) each checkpoint's state for this layer count and probe it."""
        sub = f"layers-{layers}" if len(layer_counts) > 1 else ""
        states = str(Path(args.states) / sub) if args.states else None
        save = str(Path(args.save) / sub) if args.save else None
        rng = np.random.default_rng(args.seed)
        load_stats = loads.setdefault(layers, {"intents": 0, "planned": 0, "sched_s": []})
        if states:
            for n in checkpoints:
                with open(Path(states) / f"state-{n}.pkl", "rb") as f:
                    st = pickle.load(f)
                index = OccupancyIndex(bin_s=60.0)
                if book is not None:
                    for owner in {sl.owner for sl in st.get("slots", [])}:
                        book.remove(owner)
                    book.add(st.get("slots", []))
                by_owner: dict[str, list] = {}
                for o in st["obstacles"]:
                    by_owner.setdefault(o.owner, []).append(o)
                for owner, obs in by_owner.items():
                    index.add(owner, obs)
                checkpoint(n, index, st["now"], st["live"], layers, None)
        else:
            index = OccupancyIndex(bin_s=60.0)
            ends: dict[str, float] = {}
            now = T0
            k = 0
            pending = list(checkpoints)
            wall = time.perf_counter()
            while pending:
                for owner in [o for o, e in ends.items() if e < now]:
                    index.remove(owner)
                    if book is not None:
                        book.remove(owner)
                    del ends[owner]
                while pending and len(ends) >= pending[0]:
                    checkpoint(pending.pop(0), index, now, len(ends), layers, save)
                if not pending:
                    break
                a, b, lead, v = request(rng)
                dep = now + lead
                extra = {"layers": bands_of(a, b, layers)} if layers > 1 else {}
                load_stats["intents"] += 1
                t = time.perf_counter()
                try:
                    if args.static_load:
                        route = planner.plan(vp[a].xy, vp[b].xy, dep, v)
                    else:
                        route = plan_one(a, b, dep, v, index, extra)
                    owner = f"op-{k}"
                    k += 1
                    book_slots(owner, a, b, route)
                    index.add(owner, with_gauss(planner.corridor(owner, route, BAND, *extra.values())))
                    ends[owner] = float(route.eta_late[-1]) + params.arrival_tail_s
                    load_stats["planned"] += 1
                except NoRoute:
                    pass
                load_stats["sched_s"].append(time.perf_counter() - t)
                now += 1.0 / args.rate
                if load_stats["intents"] % 500 == 0:
                    s = load_stats["sched_s"][-500:]
                    print(
                        f"    loading: {load_stats['intents']} intents, {len(ends)} live, last 500 p50 "
                        f"{pct(s, 50) * 1e3:.0f} ms p95 {pct(s, 95) * 1e3:.0f} ms, "
                        f"{time.perf_counter() - wall:.0f} s wall",
                        flush=True,
                    )

    for layers in layer_counts:
        run(layers)

    print()
    print(
        f"Metro plan load ({airspace.name}: {len(vp)} vertiports, {len(airspace.nfzs)} NFZs"
        f"{PADS_NOTE if args.pads else ''}), code "
        f"{args.code or ROOT}, load average {os.getloadavg()[0]:.2f} (shared machine)"
    )
    for layers in layer_counts:
        tag = f"L={layers} " if len(layer_counts) > 1 else ""
        if not args.states:
            st = loads[layers]
            s = st["sched_s"]
            print(
                f"{tag}loading{' (static routes, not deconflicted)' if args.static_load else ''}: "
                f"{st['intents']} intents, {st['planned']} planned, schedule() p50 "
                f"{pct(s, 50) * 1e3:.1f} ms p95 {pct(s, 95) * 1e3:.1f} ms"
            )
    for layers in layer_counts:
        if len(layer_counts) > 1:
            print(f"altitude layers {layers}" + (f" (vicinity {args.vicinity:g} m)" if layers > 1 else ""))
        print(
            f"{'live':>6} {'obstacles':>9} {'p50 ms':>8} {'p95 ms':>8} {'max ms':>8} {'CPU p50':>8} "
            f"{'CPU p95':>8} {'found':>7}"
        )
        for n in sorted(results[layers]):
            r = results[layers][n]
            print(
                f"{r['live']:6d} {r['obstacles']:9d} {r['p50'] * 1e3:8.1f} {r['p95'] * 1e3:8.1f} "
                f"{r['max'] * 1e3:8.1f} {r['cpu50'] * 1e3:8.1f} {r['cpu95'] * 1e3:8.1f} "
                f"{r['found']:3d}/{len(probes)}"
            )
    if len(layer_counts) > 1:
        print_side_by_side(results, layer_counts, len(probes))
    print("(schedule() per probe: wall ms, and CPU ms of this process)")
    return 0


def print_side_by_side(results: dict[int, dict[int, dict]], counts: list[int], probes: int) -> None:
    """Per checkpoint: each layer count's live, CPU p50/p95 (ms) and found, and the CPU p50 ratio to the
    first count."""
    base = counts[0]
    cols = " | ".join(f"L={c}: live  obst CPU p50/p95 found" for c in counts)
    print(f"side by side (ratio = CPU p50 / L={base}'s)\n  {cols} | ratios")
    for n in sorted(results[base]):
        row, ratios = [], []
        for c in counts:
            r = results[c].get(n)
            if r is None:
                row.append(f"{'-':>34}")
                continue
            cpu = f"{r['cpu50'] * 1e3:.0f}/{r['cpu95'] * 1e3:.0f}"
            row.append(f"{r['live']:9d} {r['obstacles']:5d} {cpu:>11} {r['found']:2d}/{probes:<2d}")
            if c != base:
                ratios.append(f"{r['cpu50'] / results[base][n]['cpu50']:.2f}")
        print("  " + " | ".join(row) + " | " + " ".join(ratios))


if __name__ == "__main__":
    sys.exit(main())
