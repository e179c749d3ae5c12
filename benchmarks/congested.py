"""The paper's congested-airspace experiment (section VI-C) at 3x its density, against a RUNNING service.

Drives the service over HTTP only, as an operator would (httpx; no in-process calls):

1. ``PUT /airspace`` with the DC scenario (``../shared/scenarios/washington-dc.geojson``), unless
   ``--no-load-airspace``.
2. Requested departures are the points of a Poisson process of rate ``--rate`` per second over a
   5-minute window (the paper: one every 10 s, i.e. 0.1/s, giving 31 contracts; default here 1/3 s^-1,
   3x). Each gets a vertiport pair drawn uniformly (origin != destination) and a cruise speed uniform in
   13-20 m/s, and is submitted as ``POST /operations`` with ``earliest_departure`` = the drawn time and
   ``latest_departure`` = the end of the window, so the service's 30-s shift scheduler searches inside
   the window. An intent that cannot be placed (Rejected) is dropped and the next point gets a new pair.
   When the window's points are used up, a new pass of the Poisson process over the same window starts,
   and so on until saturation: ``--saturation`` consecutive drops, or ``--max-contracts`` placed.
3. Each intent is timed: planning = the 202 answer's latency; OV = from the 202 until the operation is
   decided (polled every 50 ms; ``GET /jobs/{id}`` progress is shown in the bar).
4. The independent verification (:mod:`app.verification.flights`) flies every accepted contract of the
   run at once in BlueSky and counts conformance, intersecting published volumes, NFZ incursions,
   minimum separation and the one-shot rate.

Prints a table and writes ``benchmarks/results/congested.json``. Authentication: ``--token`` or
``$UAM_TOKEN`` (scopes uam.operations.write/read, uam.airspace.write, and utm.strategic_coordination to
read the published F3548 volumes), or ``--mint-token`` to mint a dev token with ``python -m app token``
(server in ``AUTH_MODE=dev`` on this machine).

    python benchmarks/congested.py --url http://127.0.0.1:8000 --mint-token
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run from a checkout without installing
from benchmarks import pad_audit  # noqa: E402 (after the path)

DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"
RESULTS = REPO / "benchmarks" / "results"
SCOPES = ("uam.operations.write", "uam.operations.read", "uam.airspace.write", "utm.strategic_coordination")
PAPER_CONTRACTS = 31
SPEEDS_MPS = (13.0, 20.0)  # cruise speeds of the intents, uniform
TARGET_CONTRACTS = 100


def rfc(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def parse_t(s: str) -> float:
    return datetime.fromisoformat(s.replace("Z", "+00:00")).timestamp()


def mint_token(subject: str = "congested") -> str:
    cmd = [sys.executable, "-m", "app", "token", "--subject", subject]
    for s in SCOPES:
        cmd += ["--scope", s]
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"congested: cannot mint a token: {out.stderr.strip().splitlines()[-1:]}")
    return out.stdout.strip().splitlines()[-1]


def progress(total: int | None, desc: str) -> Any:
    """A tqdm bar on stderr (tqdm is a dev dependency)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, dynamic_ncols=True, leave=True)


def poisson_points(rng: random.Random, rate: float, window_s: float) -> list[float]:
    """Arrival times (s from the window start) of a Poisson process of ``rate`` per second."""
    out, t = [], 0.0
    while True:
        t += rng.expovariate(rate)
        if t >= window_s:
            return out
        out.append(t)


def submit(
    http: httpx.Client, body: dict[str, Any], poll_s: float, timeout_s: float, bar: Any
) -> dict[str, Any]:
    """POST the intent, then poll until decided. Returns the timed record (seconds)."""
    t0 = time.perf_counter()
    r = http.post("/operations", json=body)
    plan_s = time.perf_counter() - t0
    if r.status_code not in (201, 202):
        return {
            "state": "Error",
            "http": r.status_code,
            "reason": r.text[:300],
            "plan_s": plan_s,
            "ov_s": None,
        }
    op = r.json()
    job = (op.get("job") or {}).get("href")
    deadline = time.perf_counter() + timeout_s
    last_progress = None
    while op["state"] == "Planned" and time.perf_counter() < deadline:
        time.sleep(poll_s)
        op = http.get(f"/operations/{op['id']}").json()
        if job and op["state"] == "Planned":
            j = http.get(job)
            if j.status_code == 200:
                p = j.json()
                if (p["stage"], p["progress"]) != last_progress:
                    last_progress = (p["stage"], p["progress"])
                    bar.set_postfix_str(f"job {p['stage']} {p['progress']}%", refresh=True)
    total_s = time.perf_counter() - t0
    return {
        "id": op["id"],
        "state": op["state"],
        "replans": op.get("replans", 0),
        "departure": op.get("departure"),
        "arrival": op.get("arrival"),
        "length_m": op.get("length_m"),
        "reason": op.get("rejection_reason"),
        "planned_state": r.json()["state"],
        "plan_s": plan_s,
        "ov_s": total_s - plan_s if op["state"] != "Planned" else None,
        "server_decision_s": (
            parse_t(op["decided_at"]) - parse_t(op["created_at"]) if op.get("decided_at") else None
        ),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    rng = random.Random(args.seed)
    token = args.token or os.environ.get("UAM_TOKEN") or (mint_token() if args.mint_token else None)
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    http = httpx.Client(base_url=args.url, headers=headers, timeout=60)
    try:
        http.get("/healthz").raise_for_status()
    except httpx.HTTPError as exc:
        raise SystemExit(f"congested: the service at {args.url} does not answer: {exc}") from None
    if not args.no_load_airspace:
        r = http.put("/airspace", json=pad_audit.scenario(json.loads(Path(args.airspace).read_text()), args))
        if r.status_code != 200:
            raise SystemExit(f"congested: PUT /airspace failed ({r.status_code}): {r.text[:300]}")
    airspace = http.get("/airspace")
    if airspace.status_code != 200:
        raise SystemExit(f"congested: GET /airspace failed ({airspace.status_code}): {airspace.text[:200]}")
    vertiports = sorted(
        str(f["properties"]["id"])
        for f in airspace.json()["features"]
        if f["properties"].get("kind") == "vertiport"
    )
    start = (
        args.start
        if args.start is not None
        else (math.floor(time.time() / 3600) + 24 + rng.randrange(24 * 20)) * 3600.0
    )
    window_s = args.window_s
    mc = {"speed_mode": args.speed_mode, "speed_spread_mps": args.speed_spread}
    if args.aircraft:
        mc["aircraft"] = args.aircraft

    records: list[dict[str, Any]] = []
    placed = 0
    drops_in_row = 0
    milestones: dict[str, Any] = {}
    passes = 0
    t_run = time.perf_counter()
    bar = progress(args.max_contracts, "contracts placed")
    stop = None
    try:
        while stop is None:
            passes += 1
            for offset in poisson_points(rng, args.rate, window_s):
                o, d = rng.sample(vertiports, 2)
                speed = rng.uniform(*SPEEDS_MPS)
                body = {
                    "origin": o,
                    "destination": d,
                    "earliest_departure": rfc(start + offset),
                    "latest_departure": rfc(start + window_s),
                    "cruise_speed_mps": round(speed, 3),
                    "owner": "congested",
                    "monte_carlo": mc,
                }
                rec = submit(http, body, args.poll_s, args.job_timeout_s, bar)
                rec.update(
                    {
                        "attempt": len(records) + 1,
                        "pass": passes,
                        "origin": o,
                        "destination": d,
                        "cruise_speed_mps": speed,
                    }
                )
                rec["requested_offset_s"] = offset
                records.append(rec)
                if args.partial and len(records) % 10 == 0:  # survive a kill: the records so far
                    Path(args.partial).write_text(json.dumps(records, default=str) + "\n")
                if rec["state"] == "Accepted":
                    placed += 1
                    drops_in_row = 0
                    bar.update(1)
                    for m in (PAPER_CONTRACTS, TARGET_CONTRACTS):
                        if placed == m:
                            milestones[str(m)] = {
                                "attempts": len(records),
                                "elapsed_s": time.perf_counter() - t_run,
                            }
                else:
                    drops_in_row += 1
                bar.set_description(f"placed {placed}/{len(records)} tried")
                if placed >= args.max_contracts:
                    stop = "max_contracts"
                elif drops_in_row >= args.saturation:
                    stop = f"saturation ({args.saturation} drops in a row)"
                elif len(records) >= args.max_attempts:
                    stop = "max_attempts"
                elif args.max_minutes and time.perf_counter() - t_run > 60 * args.max_minutes:
                    stop = f"time budget ({args.max_minutes:g} min)"
                if stop:
                    break
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: stop submitting, verify and write what was placed
        stop = "interrupted"
    bar.close()
    elapsed = time.perf_counter() - t_run

    verification = None
    verification_free = None
    snapshot = None
    if placed:
        from app.verification.flights import fetch_snapshot, verify

        ids = {r["id"] for r in records if r.get("id")}
        vbar = progress(placed, "fetching published volumes")
        snap = fetch_snapshot(http, ids, on_progress=lambda k, n: vbar.update(1))
        vbar.close()
        snapshot = {
            "airspace": snap.airspace,
            "constraints": snap.constraints,
            "operations": snap.operations,
            "volumes": snap.volumes,
        }
        if not args.no_verify:
            fleet = verification_fleet(args, mc)
            print(
                "congested: flying every accepted contract in BlueSky (schedule keeping) ...", file=sys.stderr
            )
            verification = verify(snap, fleet).to_dict()
            verification["model_sentence"] = fleet.describe()
            if not args.no_verify_free:
                free = replace(fleet, schedule_tau_s=None)
                print("congested: ... and again without schedule keeping ...", file=sys.stderr)
                verification_free = verify(snap, free).to_dict()
                verification_free["model_sentence"] = free.describe()
    accepted_ids = [r["id"] for r in records if r["state"] == "Accepted"]
    pads = (
        pad_audit.audit(http, accepted_ids, start - 60, start + 4 * 3600) if args.pads is not None else None
    )
    http.close()

    acc = [r for r in records if r["state"] == "Accepted"]
    deps = sorted(parse_t(r["departure"]) - start for r in acc)
    walls = [r["plan_s"] + r["ov_s"] for r in acc if r["ov_s"] is not None]
    summary = {
        "placed": placed,
        "attempts": len(records),
        "dropped": sum(1 for r in records if r["state"] == "Rejected"),
        "errors": sum(1 for r in records if r["state"] not in ("Accepted", "Rejected")),
        "placed_in_window": sum(1 for x in deps if 0 <= x <= window_s),
        "stop": stop,
        "passes": passes,
        "elapsed_s": elapsed,
        "mean_plan_s_placed": statistics.fmean(r["plan_s"] for r in acc) if acc else None,
        "mean_ov_s_placed": statistics.fmean(r["ov_s"] for r in acc if r["ov_s"] is not None)
        if acc
        else None,
        "mean_wall_s_per_placed": statistics.fmean(walls) if walls else None,
        "p95_wall_s_per_placed": sorted(walls)[int(0.95 * (len(walls) - 1))] if walls else None,
        "elapsed_s_per_placed": elapsed / placed if placed else None,
        "mean_plan_s_all": statistics.fmean(r["plan_s"] for r in records) if records else None,
        "p50_plan_s_all": statistics.median(r["plan_s"] for r in records) if records else None,
        "p50_plan_s_placed": statistics.median(r["plan_s"] for r in acc) if acc else None,
        "milestones": milestones,
        "departure_offsets_s": deps,
    }
    return {
        "config": {
            "url": args.url,
            "window_start": rfc(start),
            "window_s": window_s,
            "rate_per_s": args.rate,
            "paper_rate_per_s": 0.1,
            "speeds_mps": list(SPEEDS_MPS),
            "monte_carlo": mc,
            "seed": args.seed,
            "saturation": args.saturation,
            "max_contracts": args.max_contracts,
            "verify_aircraft_per_contract": args.verify_aircraft,
            "pads": args.pads,
            "movement_s": args.movement_s,
            "load_average": os.getloadavg(),
        },
        "pads": pads,
        "summary": summary,
        "verification": verification,
        "verification_free": verification_free,
        "records": records,
        "snapshot": snapshot,
    }


def verification_fleet(args: argparse.Namespace, mc: dict[str, Any]) -> Any:
    """The verification fleet: the Monte-Carlo's own spread (issue 13).

    Take-off uniform in the service's initial disc, one speed per aircraft uniform in cruise +- the
    Monte-Carlo's spread; schedule keeping as the verification module's default (the service's model
    assumes it). The free-flight variant is the same fleet with ``schedule_tau_s=None``.
    """
    from app.settings import load_settings
    from app.verification.flights import FlightModel

    d = load_settings().monte_carlo
    return FlightModel(
        aircraft_per_contract=args.verify_aircraft,
        seed=args.seed,
        spread="uniform",
        speed_spread_mps=float(mc.get("speed_spread_mps", d.speed_spread_mps)),
        initial_radius_m=float(mc.get("initial_radius_m", d.initial_radius_m)),
    )


def print_table(out: dict[str, Any]) -> None:
    s, v = out["summary"], out["verification"]

    def f(x: Any, fmt: str = "{:.2f}") -> str:
        return "-" if x is None else fmt.format(x)

    rows = [
        (
            f"contracts placed ({out['config']['window_s']:g}-s window)",
            f(s["placed_in_window"], "{}"),
            ">= 100" if out["config"]["window_s"] >= 300 else "(5-min target)",
            "31 in 300 s",
        ),
        ("intents tried / dropped", f"{s['attempts']} / {s['dropped']}", "", ""),
        ("stopped by", s["stop"], "", "31 reached"),
        (
            "attempts to reach 31 / 100",
            f"{s['milestones'].get('31', {}).get('attempts', '-')} / "
            f"{s['milestones'].get('100', {}).get('attempts', '-')}",
            "",
            "",
        ),
        ("mean planning s (placed)", f(s["mean_plan_s_placed"], "{:.3f}"), "", ""),
        ("mean OV s (placed)", f(s["mean_ov_s_placed"], "{:.3f}"), "", ""),
        ("mean wall s per placed (plan+OV)", f(s["mean_wall_s_per_placed"], "{:.3f}"), "<= 3", "~180"),
        ("p95 wall s per placed", f(s["p95_wall_s_per_placed"], "{:.3f}"), "", ""),
        ("run elapsed s / placed", f(s["elapsed_s_per_placed"], "{:.3f}"), "", ""),
    ]
    if v:
        rows += [
            ("verification aircraft / samples", f"{v['aircraft']} / {v['samples']}", "", "-"),
            (
                "samples inside own OV",
                f"{100 * v['inside_share']:.3f} % ({v['samples_outside_own_ov']} outside)",
                "100 %",
                "100 %",
            ),
            (
                "intersecting published volumes (pairs)",
                f"{v['intersecting_contract_pairs']} contracts, {v['intersecting_volume_pairs']} volumes",
                "0",
                "0",
            ),
            (
                "NFZ incursions (samples / routes)",
                f"{v['nfz_incursion_samples']} / {v['routes_crossing_nfz']}",
                "0",
                "0",
            ),
            ("min horizontal separation m", f(v["min_horizontal_separation_m"], "{:.1f}"), "", ""),
            (
                "one-shot rate (of accepted)",
                f"{100 * v['one_shot_rate']:.1f} % ({v['accepted_first_contract']}/{v['accepted']})"
                if v["one_shot_rate"] is not None
                else "-",
                ">= 99 %",
                "",
            ),
            (
                "first contract accepted (of contracted)",
                f"{100 * v['first_contract_rate']:.1f} % ({v['accepted_first_contract']}/{v['contracted']})"
                if v.get("first_contract_rate") is not None
                else "-",
                "",
                "",
            ),
            ("unfinished aircraft", f(v["unfinished_aircraft"], "{}"), "0", ""),
        ]
    rows += pad_audit.rows(out)
    vf = out.get("verification_free")
    if vf:
        rows += [
            (
                "inside own OV, no schedule keeping",
                f"{100 * vf['inside_share']:.3f} % ({vf['samples_outside_own_ov']} outside)",
                "not promised",
                "",
            )
        ]
    for key, label in (("verification", "schedule keeping"), ("verification_free", "free flight")):
        if out.get(key):
            print(f"verification fleet ({label}): {out[key].get('model_sentence', '-')}")
    w = max(len(r[0]) for r in rows)
    print(f"\n{'metric':<{w}}  {'ours':<34} {'target':<9} paper")
    print("-" * (w + 60))
    for r in rows:
        print(f"{r[0]:<{w}}  {str(r[1]):<34} {r[2]:<9} {r[3]}")


def _sigterm(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--url", default="http://127.0.0.1:8000")
    p.add_argument(
        "--start-service",
        action="store_true",
        help="start a throwaway local service (fresh database, API + worker, auth off) instead of --url",
    )
    p.add_argument("--workers", type=int, default=1, help="workers of --start-service")
    p.add_argument("--db-name", default="uam_bench_congested", help="the database --start-service creates")
    p.add_argument("--token", default=None, help="bearer token (default $UAM_TOKEN)")
    p.add_argument("--mint-token", action="store_true", help="mint a dev token with python -m app token")
    p.add_argument("--airspace", default=str(DC))
    p.add_argument("--no-load-airspace", action="store_true")
    p.add_argument(
        "--start", type=float, default=None, help="window start, POSIX s (default: a random future hour)"
    )
    p.add_argument("--window-s", type=float, default=300.0)
    p.add_argument("--rate", type=float, default=1 / 3, help="Poisson departures per second (paper: 0.1)")
    p.add_argument("--max-contracts", type=int, default=400)
    p.add_argument("--max-attempts", type=int, default=2000)
    p.add_argument("--saturation", type=int, default=25, help="stop after this many drops in a row")
    p.add_argument("--max-minutes", type=float, default=None, help="stop submitting after this long")
    p.add_argument("--speed-mode", default="cruise", choices=["cruise", "paper"], help="Monte-Carlo speeds")
    p.add_argument("--speed-spread", type=float, default=1.0, help="m/s around cruise (speed-mode cruise)")
    p.add_argument("--aircraft", type=int, default=None, help="Monte-Carlo aircraft (default: service's)")
    p.add_argument("--poll-s", type=float, default=0.05)
    p.add_argument("--job-timeout-s", type=float, default=300.0)
    p.add_argument("--verify-aircraft", type=int, default=5, help="verification aircraft per contract")
    p.add_argument("--no-verify", action="store_true")
    p.add_argument("--no-verify-free", action="store_true", help="skip the free-flight verification")
    p.add_argument("--seed", type=int, default=2024)
    p.add_argument("--output", default=str(RESULTS / "congested.json"))
    pad_audit.add_arguments(p)
    args = p.parse_args(argv)
    args.partial = str(Path(args.output).with_suffix(".partial.json"))
    signal.signal(signal.SIGTERM, _sigterm)
    if not Path(args.airspace).is_file() and not args.no_load_airspace:
        print(f"congested: airspace file {args.airspace} not found", file=sys.stderr)
        return 2
    if args.start_service:
        from benchmarks.local_service import local_service

        with local_service(args.db_name, workers=args.workers, env=pad_audit.service_env(args)) as base:
            args.url = base
            out = run(args)
    else:
        out = run(args)
    print_table(out)
    path = Path(args.output)
    path.parent.mkdir(parents=True, exist_ok=True)
    snapshot = out.pop("snapshot")
    path.write_text(json.dumps(out, indent=1, default=str) + "\n")
    print(f"\nwrote {path}")
    if snapshot is not None:  # geometry for the report's figures, compact
        snap_path = path.with_name(path.stem + "_snapshot.json")
        snap_path.write_text(json.dumps(snapshot, separators=(",", ":")) + "\n")
        print(f"wrote {snap_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
