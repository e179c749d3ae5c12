"""The independent end-of-run check of a metro-day service, from its database and its API.

Run: ``python benchmarks/metro_check.py --db postgresql://.../uam_metro_day_N --url http://127.0.0.1:PORT``

:mod:`benchmarks.metro_day` prints this check at the end of its run; this script runs it on a service
that is still up (a run stopped before its summary): every operation's state and rejection reason and
the server-side decision latency (created to decided) read from the database, then every contract still
published (``GET /operations/{id}/contract`` of the Accepted operations) through the pairwise check of
:mod:`app.verification.pairwise` and against the metro map's NFZs, in a plane of its own.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import Counter
from pathlib import Path

import httpx
import psycopg

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.airspace_change import Plane, volume4d, volumes_meeting_zones, zones_from  # noqa: E402


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, int(math.ceil(q / 100 * len(s))) - 1))] if s else math.nan


def reason_of(text: str | None) -> str:
    t = text or "?"
    for key in ("scheduler budget", "no feasible departure", "outside its reservation corridor", "re-plan"):
        if key in t:
            return key
    return t[:60]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", required=True, help="the service's database URL")
    ap.add_argument("--url", required=True, help="the service's base URL")
    ap.add_argument("--scenario", default=str(REPO / "scenarios" / "metro.geojson"))
    args = ap.parse_args()
    import json

    from app.verification.pairwise import find_conflicts

    scenario = json.loads(Path(args.scenario).read_text())
    with psycopg.connect(args.db) as conn:
        rows = conn.execute(
            "SELECT id::text, state, rejection_reason, extract(epoch FROM decided_at - created_at)"
            " FROM operations"
        ).fetchall()
    states = Counter(r[1] for r in rows)
    decided = [r for r in rows if r[1] != "Planned"]
    latency = [float(r[3]) for r in decided if r[3] is not None]
    rejected = Counter(reason_of(r[2]) for r in rows if r[1] == "Rejected")
    print(f"operations stored {len(rows)}: {dict(states)}")
    print(
        f"decision latency (server, created to decided) p50 {pct(latency, 50):.1f} s, "
        f"p95 {pct(latency, 95):.1f} s"
    )
    print(f"rejected by reason: {dict(rejected)}")
    corridor = rejected.get("outside its reservation corridor", 0)
    print(
        f"corridor refusals {corridor} of {len(decided)} decided "
        f"({100.0 * corridor / max(len(decided), 1):.2f} %); "
        f"spent scheduler budgets {rejected.get('scheduler budget', 0)}"
    )
    contracts = {}
    with httpx.Client(base_url=args.url, timeout=60) as http:
        for op_id, state, _, _ in rows:
            if state != "Accepted":
                continue
            r = http.get(f"/operations/{op_id}/contract")
            if r.status_code == 200:
                contracts[op_id] = r.json()["features"]
    vps = [
        f["geometry"]["coordinates"] for f in scenario["features"] if f["properties"]["kind"] == "vertiport"
    ]
    plane = Plane(sum(c[0] for c in vps) / len(vps), sum(c[1] for c in vps) / len(vps))
    conflicts = find_conflicts({i: [volume4d(f) for f in feats] for i, feats in contracts.items()})
    nfz_hits = volumes_meeting_zones(contracts, zones_from(scenario, [], plane), plane)
    print(
        f"independent check: {sum(len(v) for v in contracts.values())} published volumes of {len(contracts)} "
        f"contracts, {len(conflicts)} conflicting pairs, {len(nfz_hits)} volumes in an NFZ"
    )
    return 0 if not conflicts and not nfz_hits else 1


if __name__ == "__main__":
    sys.exit(main())
