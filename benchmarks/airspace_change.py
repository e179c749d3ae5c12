"""A constraint posted over accepted, not-yet-departed operations: are they all handled, how fast, and
are the published volumes clean afterwards?

Runs its own service (fresh database, ``python -m app serve`` and ONE ``python -m app worker``, DC
airspace, authentication off, loopback only). Steps:

1. Intents on DC route 0 -> 2 and back, departing from now + ``--lead-min`` minutes, one a minute, are
   submitted until ``--operations`` (20) are accepted (setup, not measured; the ones the commit check
   refuses are listed with their reasons).
2. A ``--box-m`` (350 m) square constraint, centred on the OV of the first contract where it meets the
   most contracts, active through every flight, is posted (``POST /constraints``, timed: the answer
   lists the operations met and does not wait for their re-plans). While the re-plans run,
   ``--probes`` (20) more constraints, small boxes that meet no operation, are posted one every
   ``--probe-every-s`` and timed too: p95 of all the posts (they wait for the airspace lock the
   re-planning worker holds at times).
3. Until every operation met is handled (Accepted on a new route version whose contract has committed,
   or Rejected with a reason): the time from the post to the last one handled, with one worker (polled
   every 0.25 s with one ``GET /operations``, so a time is at most one round late, never early).
4. An independent check of every published contract (``GET /operations/{id}/contract``):
   :mod:`app.verification.pairwise` for conflicting pairs, and a check written here (its own equal-area
   projection, its own parsing of the scenario and of ``GET /constraints``; no code of the service's
   commit check) for volumes meeting an NFZ or an active constraint in 4D.

Targets (issue 14): all handled within 60 s; POST /constraints p95 <= 500 ms; 0 volumes meeting an NFZ
or an active constraint; 0 conflicting pairs. Prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import shapely
from pyproj import Transformer
from shapely.geometry import Polygon

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
DC = REPO / ".." / "shared" / "scenarios" / "washington-dc.geojson"

from benchmarks.local_service import local_service  # noqa: E402


def iso(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def parse_time(s: str) -> float:
    return datetime.fromisoformat(s.replace("Z", "+00:00")).timestamp()


def p95(xs: list[float]) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(math.ceil(0.95 * len(s))) - 1)] if s else math.nan


# ----------------------------------------------------------------------- the independent NFZ check
class Plane:
    """A Lambert azimuthal equal-area plane (metres) centred on the data: not the service's frame."""

    def __init__(self, lon0: float, lat0: float) -> None:
        self.tr = Transformer.from_crs(
            "EPSG:4326", f"+proj=laea +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m", always_xy=True
        )

    def polygon(self, ring: list[list[float]]) -> Polygon:
        xy = np.asarray(ring, dtype=float)
        x, y = self.tr.transform(xy[:, 0], xy[:, 1])
        return Polygon(np.column_stack([x, y]))


def zones_from(scenario: dict, constraints: list[dict], plane: Plane) -> list[dict[str, Any]]:
    """Every NFZ of the scenario and every active constraint: polygon (plane metres), times, band."""
    out = []
    for f in scenario["features"]:
        p = f["properties"]
        if p.get("kind") != "nfz":
            continue
        out.append(
            {
                "id": p["id"],
                "poly": plane.polygon(f["geometry"]["coordinates"][0]),
                "t0": parse_time(p["time_start"]) if p.get("time_start") else -math.inf,
                "t1": parse_time(p["time_end"]) if p.get("time_end") else math.inf,
                "z0": p.get("altitude_lower_m", -math.inf)
                if p.get("altitude_lower_m") is not None
                else -math.inf,
                "z1": p.get("altitude_upper_m", math.inf)
                if p.get("altitude_upper_m") is not None
                else math.inf,
            }
        )
    for c in constraints:
        p = c["properties"]
        out.append(
            {
                "id": f"constraint {c['id']}",
                "poly": plane.polygon(c["geometry"]["coordinates"][0]),
                "t0": parse_time(p["time_start"]),
                "t1": parse_time(p["time_end"]),
                "z0": -math.inf if p.get("altitude_lower_m") is None else p["altitude_lower_m"],
                "z1": math.inf if p.get("altitude_upper_m") is None else p["altitude_upper_m"],
            }
        )
    return out


def volumes_meeting_zones(contracts: dict[str, list[dict]], zones: list[dict], plane: Plane) -> list[str]:
    """'op/ordinal meets zone' for every published volume meeting a zone (open intervals in time and
    altitude, touching footprints meet)."""
    hits = []
    polys = [z["poly"] for z in zones]
    tree = shapely.STRtree(polys)
    for op_id, feats in contracts.items():
        for k, f in enumerate(feats):
            p = f["properties"]
            poly = plane.polygon(f["geometry"]["coordinates"][0])
            t0, t1 = parse_time(p["time_start"]), parse_time(p["time_end"])
            z0, z1 = p["altitude_lower_m"], p["altitude_upper_m"]
            for j in tree.query(poly, predicate="intersects"):
                z = zones[int(j)]
                if t0 < z["t1"] and z["t0"] < t1 and z0 < z["z1"] and z["z0"] < z1:
                    hits.append(f"{op_id}/{k} meets {z['id']}")
    return hits


def volume4d(feature: dict) -> dict:
    """A published contract feature as an F3548 Volume4D dict (for the pairwise checker)."""
    p = feature["properties"]
    ring = feature["geometry"]["coordinates"][0][:-1]
    return {
        "volume": {
            "outline_polygon": {"vertices": [{"lng": x, "lat": y} for x, y in ring]},
            "altitude_lower": {"value": p["altitude_lower_m"], "reference": "W84", "units": "M"},
            "altitude_upper": {"value": p["altitude_upper_m"], "reference": "W84", "units": "M"},
        },
        "time_start": {"value": p["time_start"], "format": "RFC3339"},
        "time_end": {"value": p["time_end"], "format": "RFC3339"},
    }


# ----------------------------------------------------------------------- the run
def box_around(lon: float, lat: float, half_m: float) -> dict:
    dlat = half_m / 111_320.0
    dlon = half_m / (111_320.0 * math.cos(math.radians(lat)))
    ring = [
        [lon - dlon, lat - dlat],
        [lon + dlon, lat - dlat],
        [lon + dlon, lat + dlat],
        [lon - dlon, lat + dlat],
        [lon - dlon, lat - dlat],
    ]
    return {"type": "Polygon", "coordinates": [ring]}


def best_box_centre(contracts: dict[str, list[dict]], half_m: float) -> tuple[float, float]:
    """The centre (lon, lat), among the OV centres of the first contract, of the box that meets the most
    contracts (ties: the one nearest the contract's middle)."""
    first = next(iter(contracts.values()))
    plane = Plane(*np.mean(first[0]["geometry"]["coordinates"][0][:-1], axis=0))
    polys = {
        i: shapely.union_all([plane.polygon(f["geometry"]["coordinates"][0]) for f in fs])
        for i, fs in contracts.items()
    }
    best, best_n = (0.0, 0.0), -1
    mid = len(first) // 2
    for k in sorted(range(len(first)), key=lambda j: abs(j - mid)):
        ring = np.asarray(first[k]["geometry"]["coordinates"][0][:-1], dtype=float)
        lon, lat = ring.mean(axis=0)
        x, y = plane.tr.transform(lon, lat)
        b = shapely.box(x - half_m, y - half_m, x + half_m, y + half_m)
        n = sum(1 for p in polys.values() if p.intersects(b))
        if n > best_n:
            best, best_n = (float(lon), float(lat)), n
    return best


def handled(op: dict, before: dict) -> bool:
    if op["state"] == "Rejected":
        return bool(op.get("rejection_reason"))
    return (
        op["state"] == "Accepted"
        and op.get("replan") is None
        and op.get("route_version", 0) > before.get("route_version", 0)
    )


def listed_operations(http: httpx.Client, ids: set[str]) -> dict[str, dict]:
    """The operations ``ids`` as ``GET /operations`` lists them (pages of 1,000): one request a polling
    round rather than one per operation, so that the client's own polling (20 GETs every 0.25 s before)
    does not load the 2-core machine whose worker and API it measures."""
    out: dict[str, dict] = {}
    offset = 0
    while True:
        r = http.get("/operations", params={"limit": 1000, "offset": offset})
        r.raise_for_status()
        page = r.json()["operations"]
        out.update({o["id"]: o for o in page if o["id"] in ids})
        if len(page) < 1000:
            return out
        offset += len(page)


def run(args: argparse.Namespace, base: str) -> dict[str, Any]:
    scenario = json.loads(DC.read_text())
    http = httpx.Client(base_url=base, timeout=300)
    http.put("/airspace", json=scenario).raise_for_status()
    t0 = time.time() + args.lead_min * 60.0
    ids: list[str] = []
    setup_rejected: list[str] = []
    k = 0
    while len(ids) < args.operations and k < 3 * args.operations:
        o, d = ("0", "2") if k % 2 == 0 else ("2", "0")
        body = {
            "origin": o,
            "destination": d,
            "earliest_departure": iso(t0 + 60.0 * k),
            "latest_departure": iso(t0 + 60.0 * k + 600.0),
            "cruise_speed_mps": 15,
            "monte_carlo": {"aircraft": args.aircraft, "seed": k + 1},
        }
        k += 1
        r = http.post("/operations", params={"wait": "true", "timeout": 240}, json=body)
        r.raise_for_status()
        op = r.json()
        if op["state"] == "Accepted":
            ids.append(op["id"])
        else:  # the commit check refused it (reported): submit the next one
            setup_rejected.append(f"{op['state']}: {op.get('rejection_reason')}")
    print(f"{len(ids)} operations accepted", file=sys.stderr)
    submitted = k
    before = {i: http.get(f"/operations/{i}").json() for i in ids}
    contracts0 = {i: http.get(f"/operations/{i}/contract").json()["features"] for i in ids}
    lon, lat = best_box_centre(contracts0, args.box_m / 2.0)
    start = min(parse_time(b["departure"]) for b in before.values()) - 60.0
    end = max(parse_time(b["arrival"]) for b in before.values()) + 3600.0
    main = {
        "name": "benchmark closure",
        "geometry": box_around(lon, lat, args.box_m / 2.0),
        "time_start": iso(start),
        "time_end": iso(end),
    }
    t_post = time.monotonic()
    r = http.post("/constraints", json=main)
    post_ms = [1000.0 * (time.monotonic() - t_post)]
    r.raise_for_status()
    answer = r.json()
    affected = answer["properties"].get("affected_operations", [])
    met = [a["operation_id"] for a in affected]
    # probes while the re-plans run, one every --probe-every-s: small boxes beside the vertiports no
    # operation here uses (5-9), meeting none of them
    pads = [f for f in scenario["features"] if f["properties"].get("kind") == "vertiport"]
    spare = [
        f["geometry"]["coordinates"] for f in pads if str(f["properties"]["id"]) in {"5", "6", "7", "8", "9"}
    ]
    probe_met = 0
    probes = 0
    next_probe = time.monotonic()
    deadline = time.monotonic() + args.timeout_s
    done_at: dict[str, float] = {}
    while (len(done_at) < len(met) or probes < args.probes) and time.monotonic() < deadline:
        if probes < args.probes and time.monotonic() >= next_probe:
            vx, vy = spare[probes % len(spare)]
            probe = {
                "name": f"probe {probes}",
                "geometry": box_around(vx + 0.0008 * (1 + probes // len(spare)), vy, 20.0),
                "time_start": iso(start),
                "time_end": iso(start + 600.0),
            }
            t = time.monotonic()
            r = http.post("/constraints", json=probe)
            post_ms.append(1000.0 * (time.monotonic() - t))
            r.raise_for_status()
            probe_met += len(r.json()["properties"].get("affected_operations", []))
            probes += 1
            next_probe = t + args.probe_every_s
        waiting = {i for i in met if i not in done_at}
        if waiting:
            listed = listed_operations(http, waiting)
            for i in waiting:
                if handled(listed[i], before[i]):
                    done_at[i] = time.monotonic() - t_post
        time.sleep(0.25)
    final = {i: http.get(f"/operations/{i}").json() for i in ids}
    accepted = [i for i, o in final.items() if o["state"] == "Accepted"]
    contracts = {i: http.get(f"/operations/{i}/contract").json()["features"] for i in accepted}
    constraints = http.get("/constraints").json()["features"]
    plane = Plane(lon, lat)
    zone_hits = volumes_meeting_zones(contracts, zones_from(scenario, constraints, plane), plane)
    from app.verification.pairwise import find_conflicts

    pairs = find_conflicts({i: [volume4d(f) for f in feats] for i, feats in contracts.items()})
    states = [final[i]["state"] for i in met]
    return {
        "setup_submitted": submitted,
        "setup_rejected": setup_rejected,
        "operations": len(ids),
        "met": len(met),
        "handled": len(done_at),
        "replanned": sum(1 for i in met if final[i]["state"] == "Accepted" and i in done_at),
        "rejected_with_reason": sum(
            1 for i in met if final[i]["state"] == "Rejected" and final[i].get("rejection_reason")
        ),
        "unhandled": [i for i in met if i not in done_at],
        "states": {s: states.count(s) for s in set(states)},
        "all_handled_s": max(done_at.values()) if done_at else math.nan,
        "post_main_ms": post_ms[0],
        "post_p50_ms": statistics.median(post_ms),
        "post_p95_ms": p95(post_ms),
        "posts": len(post_ms),
        "probe_met": probe_met,
        "volumes_checked": sum(len(v) for v in contracts.values()),
        "volumes_meeting_zones": len(zone_hits),
        "zone_hit_examples": zone_hits[:5],
        "conflicting_pairs": len(pairs),
        "reasons": sorted(
            {final[i].get("rejection_reason") or "" for i in met if final[i]["state"] == "Rejected"}
        ),
    }


def print_table(s: dict[str, Any], args: argparse.Namespace) -> None:
    rows = [
        ("setup: submitted / accepted", f"{s['setup_submitted']} / {s['operations']}", ""),
        ("accepted operations under the constraint", f"{s['met']} of {s['operations']}", ""),
        (
            "handled (re-planned / rejected with a reason)",
            f"{s['handled']} ({s['replanned']} / {s['rejected_with_reason']})",
            f"all {s['met']}",
        ),
        ("time from POST to the last one handled", f"{s['all_handled_s']:.1f} s", "<= 60 s"),
        ("POST /constraints over the operations", f"{s['post_main_ms']:.0f} ms", ""),
        (
            f"POST /constraints p50 / p95 ({s['posts']} posts; probes met {s['probe_met']})",
            f"{s['post_p50_ms']:.0f} / {s['post_p95_ms']:.0f} ms",
            "p95 <= 500 ms",
        ),
        ("published volumes checked", f"{s['volumes_checked']}", ""),
        ("volumes meeting an NFZ or active constraint", f"{s['volumes_meeting_zones']}", "0"),
        ("conflicting pairs (pairwise)", f"{s['conflicting_pairs']}", "0"),
    ]
    w = max(len(r[0]) for r in rows)
    print(
        f"\nAirspace change: {args.operations} operations, 1 worker, {args.aircraft} MC aircraft, "
        f"{args.box_m:g}-m box"
    )
    print(f"{'':{w}}  {'measured':>22}  target")
    for name, val, target in rows:
        print(f"{name:{w}}  {val:>22}  {target}")
    if s["unhandled"]:
        print(f"unhandled: {s['unhandled']}")
    if s["setup_rejected"]:
        print("setup rejections:", *s["setup_rejected"], sep="\n  ")
    if s["reasons"]:
        print("rejection reasons:", *s["reasons"], sep="\n  ")
    if s["zone_hit_examples"]:
        print("zone hits:", *s["zone_hit_examples"], sep="\n  ")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--operations", type=int, default=20)
    ap.add_argument("--aircraft", type=int, default=20, help="Monte-Carlo aircraft per contract")
    ap.add_argument("--box-m", type=float, default=350.0)
    ap.add_argument("--probes", type=int, default=20)
    ap.add_argument("--probe-every-s", type=float, default=1.5, help="seconds between probe posts")
    ap.add_argument("--lead-min", type=float, default=20.0, help="first departure this many minutes ahead")
    ap.add_argument("--timeout-s", type=float, default=300.0)
    args = ap.parse_args()
    if args.operations < 1 or not 2 <= args.aircraft <= 1000 or args.box_m <= 0:
        print("error: --operations >= 1, --aircraft in [2, 1000], --box-m > 0", file=sys.stderr)
        return 2
    with local_service("uam_bench_airspace_change", workers=1) as base:
        s = run(args, base)
    print_table(s, args)
    ok = (
        s["handled"] == s["met"]
        and s["all_handled_s"] <= 60.0
        and s["post_p95_ms"] <= 500.0
        and s["volumes_meeting_zones"] == 0
        and s["conflicting_pairs"] == 0
    )
    print("\nall targets met" if ok else "\nsome targets missed")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
