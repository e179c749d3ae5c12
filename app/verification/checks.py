"""The verification's counts on flown samples, in its own plane geometry: samples outside their own
contract's OVs, NFZ incursions, the minimum horizontal separation, and the one-shot rates read from the
operation records."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import shapely
from scipy.spatial import cKDTree

from app.verification.model import ContractFlight, Samples, Snapshot, parse_time
from app.verification.plane import Plane


def samples_outside_own_ov(
    samples: Samples, flights: Sequence[ContractFlight], plane: Plane
) -> tuple[int, dict[str, int], dict[str, Any]]:
    """Samples not inside any valid OV of their own contract (footprint covers, altitude in band).

    Returns (count, count per operation id, diagnostics of the outside samples: ``no_valid_ov`` (no OV
    of the contract is valid at that time), ``altitude`` (valid OVs, none with the altitude),
    ``footprint`` (valid OVs, none covering the point) with the distances in metres to the nearest valid
    footprint, and the times since departure in seconds).
    """
    x, y = plane.xy(samples.lon, samples.lat)
    n = len(x)
    inside = np.zeros(n, dtype=bool)
    any_valid = np.zeros(n, dtype=bool)
    alt_ok = np.zeros(n, dtype=bool)
    gap = np.full(n, np.inf)
    for c, f in enumerate(flights):
        mine = np.flatnonzero(samples.contract == c)
        if not len(mine):
            continue
        for v in f.volumes:
            t0, t1 = parse_time(v["time_start"]["value"]), parse_time(v["time_end"]["value"])
            vol = v["volume"]
            z0, z1 = float(vol["altitude_lower"]["value"]), float(vol["altitude_upper"]["value"])
            sel = mine[(samples.t[mine] >= t0) & (samples.t[mine] <= t1) & ~inside[mine]]
            any_valid[sel] = True
            sel = sel[(samples.alt[sel] >= z0) & (samples.alt[sel] <= z1)]
            alt_ok[sel] = True
            if not len(sel):
                continue
            ring = [[q["lng"], q["lat"]] for q in vol["outline_polygon"]["vertices"]]
            poly = plane.polygon([ring])
            hit = shapely.intersects_xy(poly, x[sel], y[sel])
            inside[sel] |= hit
            miss = sel[~hit]
            if len(miss):
                d = shapely.distance(poly, shapely.points(x[miss], y[miss]))
                gap[miss] = np.minimum(gap[miss], d)
    out = ~inside
    by: dict[str, int] = {}
    for c in np.unique(samples.contract[out]).tolist():
        by[flights[c].operation_id] = int(((samples.contract == c) & out).sum())
    foot = out & alt_ok
    dep = np.array([f.departure for f in flights])
    since = samples.t - dep[samples.contract] if len(flights) else samples.t
    diag: dict[str, Any] = {
        "no_valid_ov": int((out & ~any_valid).sum()),
        "altitude": int((out & any_valid & ~alt_ok).sum()),
        "footprint": int(foot.sum()),
        "footprint_gap_m": _quantiles(gap[foot]),
        "seconds_since_departure": _quantiles(since[out]),
        "metres_from_a_turn_waypoint": _quantiles(_turn_distance(samples, flights, plane, x, y, out)),
    }
    return int(out.sum()), by, diag


def _turn_distance(
    samples: Samples,
    flights: Sequence[ContractFlight],
    plane: Plane,
    x: np.ndarray,
    y: np.ndarray,
    sel: np.ndarray,
) -> np.ndarray:
    """Distance (m) of the selected samples to the nearest interior (turn) waypoint of their route."""
    out = np.full(int(sel.sum()), np.inf)
    idx = np.flatnonzero(sel)
    for c, f in enumerate(flights):
        k = samples.contract[idx] == c
        if not k.any() or len(f.waypoints) < 3:
            continue
        wx, wy = plane.xy(f.waypoints[1:-1, 0], f.waypoints[1:-1, 1])
        d = np.hypot(x[idx[k], None] - wx[None, :], y[idx[k], None] - wy[None, :]).min(axis=1)
        out[k] = d
    return out[np.isfinite(out)]


def _quantiles(a: np.ndarray) -> dict[str, float] | None:
    if not len(a):
        return None
    q = np.quantile(a, [0.0, 0.5, 0.95, 1.0])
    return {"min": float(q[0]), "median": float(q[1]), "p95": float(q[2]), "max": float(q[3])}


def nfz_incursions(
    samples: Samples, flights: Sequence[ContractFlight], snapshot: Snapshot, plane: Plane
) -> tuple[int, int]:
    """(samples inside an NFZ or an active constraint, routes whose segments cross an NFZ)."""
    x, y = plane.xy(samples.lon, samples.lat)
    hit = np.zeros(len(x), dtype=bool)
    static = []
    for f in snapshot.airspace.get("features", []):
        p = f.get("properties") or {}
        if p.get("kind") != "nfz":
            continue
        poly = plane.polygon(f["geometry"]["coordinates"])
        static.append(poly)
        sel = np.ones(len(x), dtype=bool)
        if p.get("time_start"):
            sel &= samples.t >= parse_time(p["time_start"])
        if p.get("time_end"):
            sel &= samples.t <= parse_time(p["time_end"])
        _mark_inside(hit, poly, x, y, samples.alt, sel, p)
    for f in snapshot.constraints:
        p = f["properties"]
        poly = plane.polygon(f["geometry"]["coordinates"])
        sel = (samples.t >= parse_time(p["time_start"])) & (samples.t <= parse_time(p["time_end"]))
        _mark_inside(hit, poly, x, y, samples.alt, sel, p)
    crossing = 0
    if static:
        nfz = shapely.union_all(static)
        for f in flights:
            line = shapely.LineString(np.column_stack(plane.xy(f.waypoints[:, 0], f.waypoints[:, 1])))
            crossing += bool(line.intersects(nfz) and not line.touches(nfz))
    return int(hit.sum()), crossing


def _mark_inside(
    hit: np.ndarray,
    poly: shapely.Polygon,
    x: np.ndarray,
    y: np.ndarray,
    alt: np.ndarray,
    sel: np.ndarray,
    props: Mapping[str, Any],
) -> None:
    """Set ``hit`` for the samples of ``sel`` inside ``poly`` (plane metres) and inside the altitude band
    ``altitude_lower_m`` / ``altitude_upper_m`` of ``props`` where given (metres; ``sel`` is narrowed)."""
    if props.get("altitude_lower_m") is not None:
        sel &= alt >= float(props["altitude_lower_m"])
    if props.get("altitude_upper_m") is not None:
        sel &= alt <= float(props["altitude_upper_m"])
    idx = np.flatnonzero(sel)
    hit[idx] |= shapely.contains_xy(poly, x[idx], y[idx])


def min_horizontal_separation(
    samples: Samples, flights: Sequence[ContractFlight], plane: Plane, per_contract: int
) -> tuple[float | None, dict[str, Any] | None]:
    """Smallest horizontal distance (m) between aircraft of different contracts at the same sample time."""
    if not len(samples.t):
        return None, None
    x, y = plane.xy(samples.lon, samples.lat)
    best, where = math.inf, None
    order = np.argsort(samples.t, kind="stable")
    ts = samples.t[order]
    cuts = np.flatnonzero(np.diff(ts)) + 1
    k = per_contract + 1  # among k nearest, at least one belongs to another contract (if any exists)
    for grp in np.split(order, cuts):
        if len(np.unique(samples.contract[grp])) < 2:
            continue
        pts = np.column_stack([x[grp], y[grp]])
        d, j = cKDTree(pts).query(pts, k=min(k, len(grp)))
        d, j = np.atleast_2d(d), np.atleast_2d(j)
        other = samples.contract[grp][j] != samples.contract[grp][:, None]
        d = np.where(other, d, np.inf)
        m = np.unravel_index(np.argmin(d), d.shape)
        if d[m] < best:
            best = float(d[m])
            a, b = grp[m[0]], grp[j[m]]
            where = {
                "t": float(samples.t[a]),
                "operations": [
                    flights[samples.contract[a]].operation_id,
                    flights[samples.contract[b]].operation_id,
                ],
            }
    return (None, None) if where is None else (best, where)


def first_contract_share(operations: Sequence[Mapping[str, Any]]) -> tuple[int, float | None]:
    """(operations planned and decided by a contract, the share of them accepted on their first contract).

    Counted: Accepted ones and Rejected ones that had a route (rejected at the contract stage, after
    re-plans); intents rejected at planning (no route) never got a contract and are not counted.
    """
    contracted = [
        o for o in operations if o["state"] == "Accepted" or (o["state"] == "Rejected" and o.get("route"))
    ]
    first = sum(1 for o in contracted if o["state"] == "Accepted" and int(o.get("replans", 0)) == 0)
    return len(contracted), (first / len(contracted) if contracted else None)


def one_shot(operations: Sequence[Mapping[str, Any]]) -> tuple[int, int, float | None, int]:
    """(accepted, accepted on their first contract, the share, rejected) from the operation records."""
    accepted = [o for o in operations if o["state"] == "Accepted"]
    first = sum(1 for o in accepted if int(o.get("replans", 0)) == 0)
    rejected = sum(1 for o in operations if o["state"] == "Rejected")
    return len(accepted), first, (first / len(accepted) if accepted else None), rejected
