"""Where failing metro searches get stuck: NFZ corners, vertiport vicinities, or open air.

Run: ``python benchmarks/metro_stuck.py --states DIR --checkpoints 300,1000 [--probes 8]``

Probes saved states of ``benchmarks/metro_load.py --save`` (same probes, same planner settings) and, for
every search the scheduler runs, records how it ended (found; origin occupied at departure; destination
occupied at every arrival window; expansion cap; detour limit; budget; exhausted) and, for the time
checks of its expansions, where the expanded node lies (local metres):

* ``origin`` / ``dest``: within ``--vicinity`` m (default 1,000) of the request's origin / destination;
* ``corner``: within ``--corner`` m (default 300, one arc step) of a corner of the buffered NFZs (the
  arc-expansion graph's node ring);
* ``open``: elsewhere.

Per class: expansions, candidate legs that are statically clear, and how many of those the time check
rejected. For failed searches also the class of the expanded node closest to the destination (where the
frontier stopped) and how far along the straight line it got (1 - its distance to the goal / the
origin's).
"""

from __future__ import annotations

import argparse
import math
import pickle
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
METRO = ROOT / "scenarios" / "metro.geojson"
BAND = (60.0, 120.0)
CLASSES = ("origin", "dest", "corner", "open")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", required=True)
    ap.add_argument("--checkpoints", default="300,1000")
    ap.add_argument("--probes", type=int, default=8)
    ap.add_argument("--seed", type=int, default=22)
    ap.add_argument("--vicinity", type=float, default=1000.0, help="metres around origin/destination")
    ap.add_argument("--corner", type=float, default=300.0, help="metres around a buffered NFZ corner")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="a PlannerParams field")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))

    import app.domain.planning.astar_successors as succ_mod
    import app.domain.planning.planner as planner_mod
    from app.domain.airspace import load_scenario
    from app.domain.occupancy import OccupancyIndex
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
    corners = planner.geom.corner_xy
    vp = airspace.vertiports
    ids = sorted(vp)
    far = [(a, b) for a in ids for b in ids if a != b and math.dist(vp[a].xy, vp[b].xy) > 3000.0]
    prng = np.random.default_rng(args.seed + 1)
    probes = []
    for _ in range(args.probes):
        a, b = far[int(prng.integers(len(far)))]
        probes.append((a, b, float(prng.uniform(180.0, 720.0)), float(prng.uniform(18.0, 30.0))))

    cur: dict = {}

    def classify(x: float, y: float) -> str:
        if math.dist((x, y), cur["o"]) <= args.vicinity:
            return "origin"
        if math.dist((x, y), cur["d"]) <= args.vicinity:
            return "dest"
        if len(corners) and float(np.min(np.hypot(corners[:, 0] - x, corners[:, 1] - y))) <= args.corner:
            return "corner"
        return "open"

    orig_check = succ_mod.check_legs_in_time

    def traced_check(timing, src, cand, ok, steps, dist0):  # type: ignore[no-untyped-def]
        out, delta = orig_check(timing, src, cand, ok, steps, dist0)
        if timing is None:
            return out, delta
        c = classify(src[0], src[1])
        st = cur["search"]
        st["exp"][c] += 1
        st["clear"][c] += int(ok.sum())
        st["rejected"][c] += int(ok.sum() - out.sum())
        if not st["first"] and ok.sum() > out.sum():
            st["first"] = c
        dg = math.dist(src, cur["d"])
        st["n"] += 1
        if dg < st["best"][0] - 1.0:
            st["best"] = (dg, c)
            st["gap"] = max(st["gap"], st["n"] - st["last"])
            st["last"] = st["n"]
        return out, delta

    succ_mod.check_legs_in_time = traced_check
    orig_search = planner_mod.search

    def traced_search(problem):  # type: ignore[no-untyped-def]
        full = problem.max_expansions is None
        cur["search"] = {
            "full": full,
            "t0": time.thread_time(),
            "exp": Counter(),
            "clear": Counter(),
            "rejected": Counter(),
            "best": (math.inf, ""),
            "first": "",
            "n": 0,
            "last": 0,
            "gap": 0,
        }
        try:
            res = orig_search(problem)
        except NoRoute as exc:
            cur["search"]["cpu"] = time.thread_time() - cur["search"]["t0"]
            cur["ends"].append(("fail", exc.reason, cur["search"]))
            raise
        cur["search"]["cpu"] = time.thread_time() - cur["search"]["t0"]
        cur["search"]["expanded"] = res.expanded
        cur["ends"].append(("found", "", cur["search"]))
        return res

    planner_mod.search = traced_search
    for a, b, _, _ in probes:  # warm the per-goal tables
        cur.update(o=vp[a].xy, d=vp[b].xy, ends=[])
        planner.plan(vp[a].xy, vp[b].xy, 0.0, 20.0)

    def kind(reason: str) -> str:
        for key, name in (
            ("origin is occupied", "origin occupied at departure"),
            ("destination is occupied", "destination occupied at all arrivals"),
            ("time budget", "time budget"),
            ("exhausted", "exhausted"),
            ("shorter than", "detour limit"),
            ("expansions", "expansion cap"),
        ):
            if key in reason:
                return name
        return reason[:40]

    for n in sorted(int(c) for c in args.checkpoints.split(",")):
        with open(Path(args.states) / f"state-{n}.pkl", "rb") as f:
            st = pickle.load(f)
        index = OccupancyIndex(bin_s=60.0)
        by_owner: dict[str, list] = {}
        for o in st["obstacles"]:
            by_owner.setdefault(o.owner, []).append(o)
        for owner, obs in by_owner.items():
            index.add(owner, obs)
        now = st["now"]
        tot = {k: Counter() for k in ("exp", "clear", "rejected")}
        fail_tot = {k: Counter() for k in ("exp", "clear", "rejected")}
        ends: Counter = Counter()
        stop: Counter = Counter()
        first: Counter = Counter()
        cpu_by: dict = defaultdict(list)
        found_exp: dict = defaultdict(list)
        stall: dict = defaultdict(list)
        progress: list[float] = []
        found = 0
        print(f"\n== {st['live']} live, {len(index)} obstacles")
        for a, b, lead, v in probes:
            cur.update(o=vp[a].xy, d=vp[b].xy, ends=[])
            dep = now + lead
            c0 = time.process_time()
            try:
                schedule(
                    planner, vp[a].xy, vp[b].xy, dep, dep + 300.0, v, occupancy=index, altitude_band=BAND
                )
                ok = True
                found += 1
            except NoRoute:
                ok = False
            cpu = time.process_time() - c0
            seen: set[int] = set()
            kinds = Counter()
            for what, reason, s in cur["ends"]:
                if s is not None and id(s) in seen:
                    continue
                if s is not None:
                    seen.add(id(s))
                k = "found" if what == "found" else kind(reason)
                if s is not None:
                    k += " (full)" if s["full"] else " (quick)"
                    cpu_by[k].append(s["cpu"])
                    if what == "found":
                        found_exp[k].append(s["expanded"])
                        stall[k].append(s["gap"])
                    else:
                        stall[k].append(s["n"] - s["last"])
                kinds[k] += 1
                ends[k] += 1
                if s is None:
                    continue
                for key in tot:
                    tot[key].update(s[key])
                if what == "fail" and s["best"][1]:
                    for key in fail_tot:
                        fail_tot[key].update(s[key])
                    stop[s["best"][1]] += 1
                    first[s["first"] or "none"] += 1
                    d0 = math.dist(vp[a].xy, vp[b].xy)
                    progress.append(1.0 - s["best"][0] / d0)
            L = math.dist(vp[a].xy, vp[b].xy) / 1000
            print(
                f"  {a}->{b} {L:5.1f} km {'found' if ok else 'none '} CPU {cpu:5.2f} s: "
                + ", ".join(f"{k} {c}" for k, c in kinds.most_common())
            )
        print(
            f"  found {found}/{len(probes)}; search ends: "
            + ", ".join(f"{k} {c}" for k, c in ends.most_common())
        )
        print(f"  {'class':8} {'exp all':>8} {'exp fail':>8} {'clear legs':>10} {'rejected':>9} {'rej %':>6} "
              f"{'fail-stop':>9} {'1st block':>9}")  # fmt: skip
        for c in CLASSES:
            cl, rj = fail_tot["clear"][c], fail_tot["rejected"][c]
            print(
                f"  {c:8} {tot['exp'][c]:8d} {fail_tot['exp'][c]:8d} {cl:10d} {rj:9d} "
                f"{100.0 * rj / max(cl, 1):6.1f} {stop[c]:9d} {first[c]:9d}"
            )
        for k, xs in sorted(cpu_by.items()):
            ex = found_exp.get(k)
            print(
                f"  {k:42} n {len(xs):3d}  CPU sum {sum(xs):6.2f} s, mean {1e3 * sum(xs) / len(xs):6.0f} ms"
                + (f"; expansions p50 {np.percentile(ex, 50):.0f} max {max(ex)}" if ex else "")
                + f"; stall p50 {np.percentile(stall[k], 50):.0f} max {max(stall[k])}"
            )
        if progress:
            print(f"  failed searches' progress toward the goal: p50 {np.percentile(progress, 50):.2f}, "
                  f"min {min(progress):.2f}, max {max(progress):.2f} (1 = reached)")  # fmt: skip
    print(
        "(clear legs / rejected / rej %: statically clear candidate legs of failed searches' expansions "
        "and how many the time check rejected; fail-stop: class of the failed search's node closest to the "
        "goal; 1st block: class of the node whose leg the time check rejected first in the failed search; "
        "stall: expansions without a node closer to the goal (by 1 m): found searches their longest run, "
        "failed ones their last)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
