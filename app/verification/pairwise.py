"""Independent pairwise conflict check of published F3548 Volume4Ds.

Given many contracts, each a list of F3548-21 ``Volume4D`` dicts as published (WGS84 lon/lat outline,
altitudes in metres W84, RFC 3339 times), list every pair of volumes of *different* contracts that
intersect in 4D. This module deliberately shares no parsing or intersection code with the service
(``app.domain``): it parses the wire dicts itself and tests footprints in its own plane, a Lambert
azimuthal equal-area projection (pyproj) centred on the data, so that a bug in the service's geometry
cannot hide itself here.

Algorithm, for N volumes: sort by start time and sweep, so that only time-overlapping pairs are ever
formed (each pair once, in vectorised blocks); keep those whose altitude bands overlap and whose
contracts differ; then a bounding-box test (numpy) and the exact footprint test (shapely, vectorised).
Cost is O(N log N + P) for P time-overlapping pairs. Overlaps are open intervals in time and altitude
(volumes that only touch at an instant or at one altitude do not conflict); touching footprints do.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
import shapely
from pyproj import Transformer

# Pairs handled per vectorised block (bounds memory to a few tens of MB).
BLOCK_PAIRS = 1_000_000


class VolumeFormatError(ValueError):
    """A published volume cannot be checked (missing field, bad time, unbounded side...)."""


@dataclass(frozen=True, order=True)
class Conflict:
    """Volume ``volume_a`` of ``contract_a`` intersects volume ``volume_b`` of ``contract_b`` in 4D."""

    contract_a: str
    volume_a: int
    contract_b: str
    volume_b: int


@dataclass
class _Parsed:
    owner: np.ndarray  # (n,) int contract index
    index: np.ndarray  # (n,) int volume index within its contract
    t0: np.ndarray  # (n,) POSIX s
    t1: np.ndarray
    z0: np.ndarray  # (n,) metres W84
    z1: np.ndarray
    rings: list[np.ndarray]  # lon/lat (k, 2) per volume
    circles: list[tuple[float, float, float] | None]  # (lon, lat, radius m) for circle outlines


def find_conflicts(contracts: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[Conflict]:
    """Every 4D-intersecting pair of volumes from different contracts, sorted.

    ``contracts`` maps a contract id to its published ``Volume4D`` dicts. Each pair is reported once,
    with ``contract_a < contract_b`` in the order of the mapping's ids as strings.
    """
    ids = sorted(str(k) for k in contracts)
    by_id = {str(k): v for k, v in contracts.items()}
    parsed = _parse(ids, [by_id[i] for i in ids])
    n = len(parsed.t0)
    if n < 2:
        return []
    geoms, bbox = _footprints(parsed)

    order = np.argsort(parsed.t0, kind="stable")
    ts, te = parsed.t0[order], parsed.t1[order]
    # For the k-th volume in start order, partners are the later-starting ones that start before it ends.
    hi = np.searchsorted(ts, te, side="left")
    counts = np.maximum(hi - np.arange(n) - 1, 0)

    found: list[tuple[np.ndarray, np.ndarray]] = []
    k = 0
    cum = np.cumsum(counts)
    while k < n:
        # take rows k..k_end-1 whose pairs fit in one block (at least one row)
        base = cum[k - 1] if k > 0 else 0
        k_end = int(np.searchsorted(cum, base + BLOCK_PAIRS, side="right"))
        k_end = max(k_end, k + 1)
        rows = np.arange(k, k_end)
        c = counts[rows]
        total = int(c.sum())
        if total:
            first = np.repeat(rows, c)
            starts = np.repeat(np.cumsum(c) - c, c)
            second = first + 1 + (np.arange(total) - starts)
            found.append(_filter(order[first], order[second], parsed, geoms, bbox))
        k = k_end

    out: list[Conflict] = []
    for a, b in found:
        for i, j in zip(a.tolist(), b.tolist(), strict=True):
            if parsed.owner[i] > parsed.owner[j]:
                i, j = j, i
            out.append(
                Conflict(
                    ids[parsed.owner[i]], int(parsed.index[i]), ids[parsed.owner[j]], int(parsed.index[j])
                )
            )
    out.sort()
    return out


def conflicting_contracts(conflicts: Iterable[Conflict]) -> set[tuple[str, str]]:
    """The distinct (contract_a, contract_b) pairs among ``conflicts``."""
    return {(c.contract_a, c.contract_b) for c in conflicts}


# -------------------------------------------------------------------- internals


def _filter(
    i: np.ndarray, j: np.ndarray, p: _Parsed, geoms: np.ndarray, bbox: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Keep the pairs (i, j) of different contracts that overlap in time, altitude and footprint."""
    keep = (p.t0[i] < p.t1[j]) & (p.t0[j] < p.t1[i])
    keep &= (p.z0[i] < p.z1[j]) & (p.z0[j] < p.z1[i])
    keep &= p.owner[i] != p.owner[j]
    i, j = i[keep], j[keep]
    keep = (bbox[i, 0] <= bbox[j, 2]) & (bbox[j, 0] <= bbox[i, 2])
    keep &= (bbox[i, 1] <= bbox[j, 3]) & (bbox[j, 1] <= bbox[i, 3])
    i, j = i[keep], j[keep]
    if len(i) == 0:
        return i, j
    hit = shapely.intersects(geoms[i], geoms[j])
    return i[hit], j[hit]


def _footprints(p: _Parsed) -> tuple[np.ndarray, np.ndarray]:
    """Footprints as shapely polygons in an equal-area plane centred on the data, and their bboxes."""
    all_pts = np.vstack([r for r in p.rings if r is not None and len(r)])
    lon0 = float((all_pts[:, 0].min() + all_pts[:, 0].max()) / 2)
    lat0 = float((all_pts[:, 1].min() + all_pts[:, 1].max()) / 2)
    proj = Transformer.from_crs(
        "EPSG:4326", f"+proj=laea +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m", always_xy=True
    )
    geoms = np.empty(len(p.rings), dtype=object)
    for k, (ring, circ) in enumerate(zip(p.rings, p.circles, strict=True)):
        if circ is not None:
            x, y = proj.transform(circ[0], circ[1])
            n = 16  # quad segments; push the vertices out so that the polygon contains the circle
            geoms[k] = shapely.buffer(shapely.Point(x, y), circ[2] / math.cos(math.pi / (4 * n)), quad_segs=n)
        else:
            x, y = proj.transform(ring[:, 0], ring[:, 1])
            geoms[k] = shapely.Polygon(np.column_stack([x, y]))
    shapely.prepare(geoms)
    return geoms, shapely.bounds(geoms)


def _parse(ids: list[str], volume_lists: list[Sequence[Mapping[str, Any]]]) -> _Parsed:
    owner, index, t0, t1, z0, z1 = [], [], [], [], [], []
    rings: list[np.ndarray] = []
    circles: list[tuple[float, float, float] | None] = []
    for c, (cid, vols) in enumerate(zip(ids, volume_lists, strict=True)):
        for k, v in enumerate(vols):
            where = f"contract {cid} volume {k}"
            try:
                vol = v["volume"]
                a, b = _time(v["time_start"]), _time(v["time_end"])
                lo, hi = _alt(vol["altitude_lower"]), _alt(vol["altitude_upper"])
                if "outline_polygon" in vol and vol["outline_polygon"] is not None:
                    ring = np.array(
                        [[float(q["lng"]), float(q["lat"])] for q in vol["outline_polygon"]["vertices"]]
                    )
                    if len(ring) < 3 or not np.isfinite(ring).all():
                        raise VolumeFormatError("outline_polygon needs 3 or more finite vertices")
                    rings.append(ring)
                    circles.append(None)
                else:
                    circ = vol["outline_circle"]
                    lon, lat = float(circ["center"]["lng"]), float(circ["center"]["lat"])
                    rings.append(np.array([[lon, lat]]))
                    circles.append((lon, lat, float(circ["radius"]["value"])))
            except (KeyError, TypeError, ValueError) as exc:
                raise VolumeFormatError(f"{where}: {exc.__class__.__name__}: {exc}") from None
            owner.append(c)
            index.append(k)
            t0.append(a)
            t1.append(b)
            z0.append(lo)
            z1.append(hi)
    return _Parsed(
        owner=np.asarray(owner, dtype=np.int64),
        index=np.asarray(index, dtype=np.int64),
        t0=np.asarray(t0, dtype=float),
        t1=np.asarray(t1, dtype=float),
        z0=np.asarray(z0, dtype=float),
        z1=np.asarray(z1, dtype=float),
        rings=rings,
        circles=circles,
    )


def _time(t: Mapping[str, Any]) -> float:
    return rfc3339_seconds(str(t["value"]))


def rfc3339_seconds(value: str) -> float:
    """RFC 3339 (with a zone) -> POSIX seconds; :class:`VolumeFormatError` without a zone."""
    if value.endswith(("Z", "z")):
        value = value[:-1] + "+00:00"
    dt = datetime.fromisoformat(value)
    if dt.tzinfo is None:
        raise VolumeFormatError(f"time {value!r} has no zone")
    return dt.timestamp()


def _alt(a: Mapping[str, Any]) -> float:
    if a.get("reference", "W84") != "W84" or a.get("units", "M") != "M":
        raise VolumeFormatError(f"altitude must be W84 metres, got {a!r}")
    return float(a["value"])
