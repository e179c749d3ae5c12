"""The report's PNG figures (matplotlib, Agg) and the figure data cut from a congested run's snapshot:
the airspace with the accepted routes and OV footprints, one route's valid OVs at four times, the
departures and the per-contract timings. Coordinates are WGS84 lon/lat (degrees), times RFC 3339."""

from __future__ import annotations

import gzip
import json
import math
from datetime import datetime
from pathlib import Path
from typing import Any


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_airspace(ax: Any, airspace: dict[str, Any], labels: bool = True) -> None:
    for f in airspace["features"]:
        p, g = f["properties"], f["geometry"]
        if p.get("kind") == "operational_bounds":
            x, y = zip(*g["coordinates"][0], strict=True)
            ax.plot(x, y, color="#333", lw=1)
        elif p.get("kind") == "nfz":
            x, y = zip(*g["coordinates"][0], strict=True)
            ax.fill(x, y, color="#e04646", alpha=0.3, lw=0.6, ec="#b22")
        elif p.get("kind") == "vertiport":
            lon, lat = g["coordinates"][:2]
            ax.plot(lon, lat, "o", color="#1f4fd1", ms=4, zorder=5)
            if labels:
                ax.annotate(str(p["id"]), (lon, lat), xytext=(3, 3), textcoords="offset points", fontsize=7)
    lat0 = _lat0(airspace)
    ax.set_aspect(1 / math.cos(math.radians(lat0)))
    ax.set_xlabel("longitude (deg)")
    ax.set_ylabel("latitude (deg)")


def _lat0(airspace: dict[str, Any]) -> float:
    for f in airspace["features"]:
        if f["properties"].get("kind") == "operational_bounds":
            ys = [c[1] for c in f["geometry"]["coordinates"][0]]
            return (min(ys) + max(ys)) / 2
    return 0.0


def _ring(v: dict[str, Any]) -> tuple[list[float], list[float]]:
    pts = v["volume"]["outline_polygon"]["vertices"]
    return [q["lng"] for q in pts] + [pts[0]["lng"]], [q["lat"] for q in pts] + [pts[0]["lat"]]


def _t(v: dict[str, Any], key: str) -> float:
    return datetime.fromisoformat(v[key]["value"].replace("Z", "+00:00")).timestamp()


def figure_airspace(snap: dict[str, Any], path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 8))
    _draw_airspace(ax, snap["airspace"])
    cmap = plt.get_cmap("tab20")
    accepted = [o for o in snap["operations"] if o["state"] == "Accepted"]
    for k, op in enumerate(accepted):
        c = cmap(k % 20)
        for v in snap["volumes"].get(op["id"], []):
            x, y = _ring(v)
            ax.fill(x, y, color=c, alpha=0.25, lw=0)
        x, y = zip(*op["route"]["coordinates"], strict=True)
        ax.plot(x, y, color=c, lw=0.8)
    ax.set_title(f"DC airspace: {len(accepted)} accepted contracts, routes and OV footprints")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def figure_route_ovs(snap: dict[str, Any], path: Path) -> str | None:
    """The longest accepted route with its OVs valid at four times (others' OVs valid then in grey)."""
    accepted = [o for o in snap["operations"] if o["state"] == "Accepted" and snap["volumes"].get(o["id"])]
    if not accepted:
        return None
    op = max(accepted, key=lambda o: o.get("length_m") or 0)
    mine = snap["volumes"][op["id"]]
    t0, t1 = _t(mine[0], "time_start"), _t(mine[-1], "time_end")
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 10))
    for ax, frac in zip(axes.ravel(), (0.1, 0.35, 0.6, 0.85), strict=True):
        t = t0 + frac * (t1 - t0)
        _draw_airspace(ax, snap["airspace"], labels=False)
        for oid, vols in snap["volumes"].items():
            if oid == op["id"]:
                continue
            for v in vols:
                if _t(v, "time_start") <= t <= _t(v, "time_end"):
                    ax.fill(*_ring(v), color="#777", alpha=0.5, lw=0)
        x, y = zip(*op["route"]["coordinates"], strict=True)
        ax.plot(x, y, color="#1a9850", lw=1)
        xs, ys = [], []
        for v in mine:
            if _t(v, "time_start") <= t <= _t(v, "time_end"):
                rx, ry = _ring(v)
                ax.fill(rx, ry, color="#1a9850", alpha=0.6, ec="#0b5", lw=0.8)
                xs += rx
                ys += ry
        if xs:  # zoom to a 2-km box around this operation's valid OVs
            cx, cy = (min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2
            half_lat = 1000 / 111_320
            half_lon = half_lat / math.cos(math.radians(cy))
            ax.set_xlim(cx - half_lon, cx + half_lon)
            ax.set_ylim(cy - half_lat, cy + half_lat)
        ax.ticklabel_format(useOffset=False)
        ax.tick_params(labelsize=7)
        ax.set_title(f"t = departure + {t - t0:.0f} s (2 km box)", fontsize=10)
    fig.suptitle(
        f"Operation {op['id'][:8]} ({op['origin'].get('vertiport')} -> {op['destination'].get('vertiport')}, "
        f"{(op.get('length_m') or 0) / 1000:.1f} km): its valid OVs (green) and everyone else's (grey)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return op["id"]


def figure_departures(cong: dict[str, Any], path: Path) -> None:
    plt = _plt()
    deps = cong["summary"]["departure_offsets_s"]
    w = cong["config"]["window_s"]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.hist(deps, bins=[i * 30 for i in range(int(w // 30) + 2)], color="#4477aa", ec="white")
    ax.set_xlabel("departure (s after the window start)")
    ax.set_ylabel("contracts")
    ax.set_title(f"Departures of the {len(deps)} placed contracts (30-s bins; the paper's Fig. 5 had 31)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def figure_timings(cong: dict[str, Any], path: Path) -> None:
    plt = _plt()
    acc = [r for r in cong["records"] if r["state"] == "Accepted" and r.get("ov_s") is not None]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot([r["plan_s"] for r in acc], ".", label="planning (202 answer)")
    ax.plot([r["ov_s"] for r in acc], ".", label="OV generation and commit")
    ax.set_xlabel("placed contract (in order)")
    ax.set_ylabel("seconds")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title("Per-contract wall time as the airspace fills")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def figure_data(snap: dict[str, Any]) -> dict[str, Any]:
    """What the figures read from a run's snapshot: the airspace, each operation's state, pair, route and
    length, and its published volumes' outlines (lon/lat rounded to 1e-6 deg, ~0.1 m) and times."""
    keep = ("id", "state", "origin", "destination", "route", "length_m")

    def vol(v: dict[str, Any]) -> dict[str, Any]:
        pts = v["volume"]["outline_polygon"]["vertices"]
        return {
            "volume": {
                "outline_polygon": {
                    "vertices": [{"lng": round(q["lng"], 6), "lat": round(q["lat"], 6)} for q in pts]
                }
            },
            "time_start": {"value": v["time_start"]["value"]},
            "time_end": {"value": v["time_end"]["value"]},
        }

    return {
        "airspace": snap["airspace"],
        "operations": [{k: o.get(k) for k in keep} for o in snap["operations"]],
        "volumes": {oid: [vol(v) for v in vs] for oid, vs in snap["volumes"].items()},
    }


def figure_input(run_json: Path) -> dict[str, Any] | None:
    """The figure data of a congested run: cut now from its snapshot when that is on this machine
    (and newer), else the committed ``*_figures.json.gz``."""
    snap = run_json.with_name(run_json.stem + "_snapshot.json")
    gz = run_json.with_name(run_json.stem + "_figures.json.gz")
    if snap.exists() and (not gz.exists() or snap.stat().st_mtime > gz.stat().st_mtime):
        data = figure_data(json.loads(snap.read_text()))
        gz.write_bytes(gzip.compress(json.dumps(data, separators=(",", ":")).encode(), 9, mtime=0))
        return data
    return json.loads(gzip.decompress(gz.read_bytes())) if gz.exists() else None
