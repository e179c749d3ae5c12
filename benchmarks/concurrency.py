"""Concurrency benchmark: many clients, crossing routes, overlapping departure windows, no conflict.

Starts two API processes (``python -m app serve``) and two workers (``python -m app worker``: BlueSky
contracts and the notification outbox) on a throwaway database ``uam_bench_conc`` next to
``DATABASE_URL``, with real dev-key bearer tokens (AUTH_MODE=dev). N clients (threads) submit the
intents over HTTP (``POST /operations?wait=true``) to the two APIs in turn; every intent must end
Accepted or Rejected with a reason. Then an independent pairwise check
(:mod:`app.verification.pairwise`, no code shared with the service's geometry) of every Accepted
contract's published F3548 Volume4Ds (``GET /uss/v1/operational_intents/{id}``) counts 4D conflicts.

Printed: accepted / rejected (with reasons) / lost / stuck / 5xx, decision latency p50/p95, wall time,
and the pairwise check (volumes, conflicting pairs, seconds).

    python benchmarks/concurrency.py [--intents 200] [--clients 16] [--aircraft 20]
        [--search-tries 0,3] [--no-wait]

``--search-tries 0,3`` runs the same intents twice, on fresh databases: every route search under the
airspace lock, then searches without it (checked under it); ``--no-wait`` times the POST's own answer
(planning) apart from the decision.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # run from a checkout without installing
DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"

# Crossing vertiport pairs of the DC scenario, both directions (the routes cross near the centre).
PAIRS = [
    ("0", "2"), ("2", "0"), ("1", "7"), ("7", "1"), ("3", "6"), ("6", "3"), ("4", "9"), ("9", "4"),
    ("5", "7"), ("7", "5"), ("8", "6"), ("6", "8"), ("0", "9"), ("9", "0"), ("3", "2"), ("2", "3"),
]  # fmt: skip


def iso(t: float) -> str:
    from app.domain.volume4d import f3548_time

    return f3548_time(t)["value"]


def make_intents(n: int, t0: float, aircraft: int = 20, spread_s: float = 1200.0) -> list[dict]:
    """``n`` intents over crossing pairs; 5-min departure windows starting within ``spread_s`` of t0."""
    out = []
    for i in range(n):
        o, d = PAIRS[i % len(PAIRS)]
        start = t0 + (i * 37.0) % spread_s
        out.append(
            {
                "origin": o,
                "destination": d,
                "earliest_departure": iso(start),
                "latest_departure": iso(start + 300.0),
                "cruise_speed_mps": 15,
                "monte_carlo": {"aircraft": aircraft, "seed": i + 1},
            }
        )
    return out


@dataclass
class LoadResult:
    ops: dict[str, dict] = field(default_factory=dict)  # id -> final operation
    statuses: Counter = field(default_factory=Counter)
    server_errors: list[str] = field(default_factory=list)
    failed_submissions: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    latencies_s: list[float] = field(default_factory=list)
    post_latencies_s: list[float] = field(default_factory=list)  # until the POST's answer
    wall_s: float = 0.0


def run_load(
    bases: list[str],
    tokens: list[str],
    intents: list[dict],
    clients: int,
    wait_s: float = 600.0,
    wait: bool = True,
) -> LoadResult:
    """Submit every intent (client k uses tokens[k % len]) and follow it until decided or ``wait_s``:
    with ``wait`` the POST waits for the decision (``?wait=true``), else it answers once planned and the
    client polls."""
    res = LoadResult()
    lock = threading.Lock()
    t_start = time.monotonic()

    def one(i: int) -> None:
        base = bases[i % len(bases)]
        hdr = {"Authorization": f"Bearer {tokens[i % len(tokens)]}"}
        t = time.monotonic()
        deadline = t + wait_s
        with httpx.Client(timeout=wait_s + 60) as http:
            op = None
            for _ in range(5):  # a connection error before the answer is retried as a new submission
                try:
                    sent = time.monotonic()
                    r = http.post(
                        f"{base}/operations",
                        params={"wait": "true", "timeout": min(wait_s, 590.0)} if wait else {},
                        json=intents[i],
                        headers=hdr,
                    )
                except httpx.HTTPError as exc:
                    with lock:
                        res.failed_submissions.append(f"{i}: {type(exc).__name__}")
                    time.sleep(1.0)
                    continue
                with lock:
                    res.statuses[r.status_code] += 1
                    if r.status_code >= 500:
                        res.server_errors.append(f"POST {r.status_code}: {r.text[:200]}")
                if r.status_code in (201, 202):
                    op = r.json()
                    with lock:
                        res.post_latencies_s.append(time.monotonic() - sent)
                    break
                if r.status_code < 500:  # refused as input: not retried
                    with lock:
                        res.refused.append(f"POST {r.status_code}: {r.text[:300]}")
                    return
                time.sleep(1.0)
            if op is None:
                return
            while op["state"] == "Planned" and time.monotonic() < deadline:
                time.sleep(1.0)
                r = http.get(f"{base}/operations/{op['id']}", headers=hdr)
                with lock:
                    res.statuses[r.status_code] += 1
                    if r.status_code >= 500:
                        res.server_errors.append(f"GET {r.status_code}: {r.text[:200]}")
                if r.status_code == 200:
                    op = r.json()
        with lock:
            res.ops[op["id"]] = op
            if op["state"] != "Planned":
                res.latencies_s.append(time.monotonic() - t)

    with ThreadPoolExecutor(max_workers=clients) as pool:
        list(pool.map(one, range(len(intents))))
    res.wall_s = time.monotonic() - t_start
    return res


def published_volumes(base: str, uss_token: str, ids: list[str]) -> dict[str, list[dict]]:
    """The F3548 Volume4Ds of each Accepted operation, as its USS publishes them."""
    out = {}
    with httpx.Client(timeout=60, headers={"Authorization": f"Bearer {uss_token}"}) as http:
        for i in ids:
            r = http.get(f"{base}/uss/v1/operational_intents/{i}")
            r.raise_for_status()
            out[i] = r.json()["operational_intent"]["details"]["volumes"]
    return out


def _reason(text: str | None) -> str:
    """A rejection reason's category (the ids of the conflicting operations dropped)."""
    text = text or "?"
    if text.startswith("no route"):
        return "no route"
    if "re-plan found no route" in text:
        return "contract conflict, re-plan found no route"
    if "re-plan" in text:
        return "contract conflict after the re-plans"
    return text.split(":")[0]


def summarize(res: LoadResult, n: int, volumes: dict[str, list[dict]]) -> dict:
    from app.verification.pairwise import find_conflicts

    t = time.perf_counter()
    conflicts = find_conflicts(volumes)
    check_s = time.perf_counter() - t
    states = Counter(o["state"] for o in res.ops.values())
    reasons = Counter(
        _reason(o.get("rejection_reason")) for o in res.ops.values() if o["state"] == "Rejected"
    )
    lat = sorted(res.latencies_s)
    post = sorted(res.post_latencies_s)
    return {
        "intents": n,
        "accepted": states.get("Accepted", 0),
        "rejected": states.get("Rejected", 0),
        "rejected_without_reason": sum(
            1 for o in res.ops.values() if o["state"] == "Rejected" and not o.get("rejection_reason")
        ),
        "reasons": dict(reasons),
        "lost": n - len(res.ops),
        "stuck": states.get("Planned", 0),
        "http_5xx": len(res.server_errors),
        "statuses": dict(res.statuses),
        "p50_s": statistics.median(lat) if lat else math.nan,
        "p95_s": lat[min(len(lat) - 1, int(round(0.95 * (len(lat) - 1))))] if lat else math.nan,
        "post_p50_s": statistics.median(post) if post else math.nan,
        "post_p95_s": post[min(len(post) - 1, int(round(0.95 * (len(post) - 1))))] if post else math.nan,
        "wall_s": res.wall_s,
        "volumes_checked": sum(len(v) for v in volumes.values()),
        "conflicting_pairs": len(conflicts),
        "check_s": check_s,
    }


def print_table(s: dict, clients: int, apis: int, workers: int) -> None:
    print(
        f"\nConcurrency: {s['intents']} intents, {clients} clients, {apis} API processes, {workers} workers"
    )
    print(f"{'metric':<34}{'value':>14}")
    rows = [
        ("accepted", s["accepted"]),
        ("rejected (with a reason)", s["rejected"] - s["rejected_without_reason"]),
        ("rejected without a reason", s["rejected_without_reason"]),
        ("lost", s["lost"]),
        ("stuck (not decided)", s["stuck"]),
        ("HTTP 5xx answers", s["http_5xx"]),
        ("POST answer p50 (s)", f"{s['post_p50_s']:.2f}"),
        ("POST answer p95 (s)", f"{s['post_p95_s']:.2f}"),
        ("decision latency p50 (s)", f"{s['p50_s']:.1f}"),
        ("decision latency p95 (s)", f"{s['p95_s']:.1f}"),
        ("wall time (s)", f"{s['wall_s']:.1f}"),
        ("published Volume4Ds checked", s["volumes_checked"]),
        ("pairwise 4D conflicts", s["conflicting_pairs"]),
        ("pairwise check time (s)", f"{s['check_s']:.2f}"),
    ]
    for k, v in rows:
        print(f"{k:<34}{v!s:>14}")
    print(f"rejection reasons: {s['reasons']}; HTTP statuses: {s['statuses']}")


# -------------------------------------------------------------------- standalone run


def _start(args: list[str], env: dict, log: Path) -> subprocess.Popen:
    fh = open(log, "w")  # noqa: SIM115 (closed with the process)
    return subprocess.Popen(
        [sys.executable, "-m", "app", *args], env=env, cwd=REPO, stdout=fh, stderr=subprocess.STDOUT
    )


def _wait_healthy(base: str, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"API {base} exited at start-up")
        try:
            if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            time.sleep(0.3)
    raise SystemExit(f"API {base} did not start")


def run_mode(args: argparse.Namespace, intents: list[dict], search_tries: int) -> dict:
    """One run on a fresh throwaway database: two APIs and two workers with ``PLANNING_SEARCH_TRIES``
    = ``search_tries``, the load, the independent pairwise check. Returns the summary."""
    import json
    import socket

    import psycopg
    from psycopg import sql

    from app.adapters.db.migrate import upgrade_to_head
    from app.api.auth import SCOPE_STRATEGIC_COORDINATION, AuthSettings, mint_dev_token
    from app.bootstrap import build
    from app.services.airspace.importing import import_airspace
    from app.settings import DatabaseSettings, Settings

    admin = os.environ.get("DATABASE_URL", "postgresql://postgres@127.0.0.1:5432/uam")
    base_url = admin.rpartition("/")[0]
    name = "uam_bench_conc"
    with psycopg.connect(f"{base_url}/postgres", autocommit=True) as conn:
        conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name)))
        conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(name)))
    url = f"{base_url}/{name}"
    tmp = Path(tempfile.mkdtemp(prefix="uam-conc-"))
    procs: list[subprocess.Popen] = []
    try:
        upgrade_to_head(DatabaseSettings(url=url).sqlalchemy_url)
        c = build(Settings(database=DatabaseSettings(url=url)))
        try:
            import_airspace(c.ctx, json.loads(DC.read_text()))
        finally:
            c.close()
        keys = tmp / "keys"
        auth = AuthSettings(mode="dev", dev_key_dir=keys)
        env = {**os.environ, "DATABASE_URL": url, "AUTH_MODE": "dev", "AUTH_DEV_KEY_DIR": str(keys)}
        env["PYTHONPATH"] = str(REPO)
        env["PLANNING_SEARCH_TRIES"] = str(search_tries)
        bases = []
        for k in range(2):
            with socket.socket() as sock:
                sock.bind(("127.0.0.1", 0))
                port = sock.getsockname()[1]
            base = f"http://127.0.0.1:{port}"
            p = _start(
                ["serve", "--port", str(port), "--log-level", "warning"],
                {**env, "USS_BASE_URL": base},
                tmp / f"api{k}.log",
            )
            procs.append(p)
            _wait_healthy(base, p)
            bases.append(base)
        for k in range(2):
            procs.append(_start(["worker"], env, tmp / f"worker{k}.log"))
        tokens = [mint_dev_token(auth, f"operator-{k}") for k in range(args.clients)]
        uss = mint_dev_token(auth, "auditor-uss", [SCOPE_STRATEGIC_COORDINATION])
        res = run_load(bases, tokens, intents, args.clients, wait=not args.no_wait)
        accepted = [i for i, o in res.ops.items() if o["state"] == "Accepted"]
        return summarize(res, args.intents, published_volumes(bases[0], uss, accepted))
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        with psycopg.connect(f"{base_url}/postgres", autocommit=True) as conn:
            conn.execute(sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(sql.Identifier(name)))


def print_comparison(runs: list[tuple[int, dict]]) -> None:
    """The runs side by side, one column per ``PLANNING_SEARCH_TRIES``."""
    print("\nSide by side (same intents, same machine, one run after the other)")
    head = "".join(f"{'tries=' + str(k) + (' (under the lock)' if k == 0 else ''):>26}" for k, _ in runs)
    print(f"{'metric':<30}{head}")
    rows = [
        ("accepted", "accepted", "{}"),
        ("rejected", "rejected", "{}"),
        ("POST answer p50 (s)", "post_p50_s", "{:.2f}"),
        ("POST answer p95 (s)", "post_p95_s", "{:.2f}"),
        ("decision latency p50 (s)", "p50_s", "{:.1f}"),
        ("decision latency p95 (s)", "p95_s", "{:.1f}"),
        ("wall time (s)", "wall_s", "{:.1f}"),
        ("pairwise 4D conflicts", "conflicting_pairs", "{}"),
    ]
    for label, key, fmt in rows:
        print(f"{label:<30}" + "".join(f"{fmt.format(s[key]):>26}" for _, s in runs))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--intents", type=int, default=200)
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--aircraft", type=int, default=20, help="Monte-Carlo aircraft per contract")
    ap.add_argument(
        "--search-tries",
        default="3",
        help="comma list of PLANNING_SEARCH_TRIES, one run each (0: every route search under the lock)",
    )
    ap.add_argument("--no-wait", action="store_true", help="POST without ?wait=true, then poll")
    args = ap.parse_args()
    try:
        modes = [int(x) for x in args.search_tries.split(",")]
    except ValueError:
        print("error: --search-tries takes a comma list of whole numbers", file=sys.stderr)
        return 2
    if args.intents < 1 or args.clients < 1 or not 2 <= args.aircraft <= 1000 or any(m < 0 for m in modes):
        print("error: --intents and --clients must be >= 1, --aircraft in [2, 1000]", file=sys.stderr)
        return 2
    t0 = math.floor(time.time() / 3600.0) * 3600.0 + 2 * 86400.0
    intents = make_intents(args.intents, t0, aircraft=args.aircraft)
    runs = []
    for tries in modes:
        s = run_mode(args, intents, tries)
        print(f"\nPLANNING_SEARCH_TRIES={tries}", end="")
        print_table(s, args.clients, 2, 2)
        runs.append((tries, s))
    if len(runs) > 1:
        print_comparison(runs)
    ok = all(
        s["conflicting_pairs"] == 0 and s["lost"] == 0 and s["stuck"] == 0 and s["http_5xx"] == 0
        for _, s in runs
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
