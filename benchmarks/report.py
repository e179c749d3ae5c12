"""``make report``: benchmarks/results/REPORT.md with the paper's tables beside ours, the congested runs,
the scaling curve and PNG figures (matplotlib, Agg).

Every input is a file in ``benchmarks/results/`` that is committed, or is produced now by the script that
prints it (one benchmark at a time, in this order):

* Table I: the stdout of ``benchmarks/route_table.py`` (``route_table.txt``);
* Table II: the stdout of ``benchmarks/ov_table.py`` (``ov_table.txt``), and its cross-check by the
  verification module, the stdout of ``benchmarks/ov_crosscheck.py`` (``ov_crosscheck.txt``);
* planning and the service under load: the stdout of ``benchmarks/planner_load.py`` and
  ``benchmarks/service_load.py`` (``planner_load.txt``, ``service_load.txt``);
* the congested runs: ``benchmarks/congested.py --start-service --window-s W --seed N`` for each seed of
  ``--congested-seeds`` (default seeds 1, 2, 3 with a 120-s window and seed 4 with the paper's 300 s; the
  service's settings were chosen on seed 2024, which is not reported), each giving
  ``congested_seed{N}.json`` (committed) and its stdout ``congested_seed{N}.txt``; the figures of the
  ``--figure-seed`` run (4) are drawn from ``congested_seed{N}_figures.json.gz`` (committed: the airspace,
  the operations' routes and the published volume outlines, cut from the run's snapshot);
* the scaling run: ``scaling.json`` + ``scaling.png`` from ``benchmarks/scaling.py`` (run only with
  ``--rerun-scaling``: long).

    python benchmarks/report.py [--rerun-tables] [--rerun-congested] [--rerun-scaling] [--no-run]
                                [--congested-seeds 1,2,3,4:300] [--congested-window-s 120]
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"

PAPER_TABLE_I = [  # route, direct km, A* km, RRT km, A* s, RRT s (the paper's Table I)
    ("0-2", 10.01, 12.39, 14.83, 10.04, 1.86),
    ("6-4", 12.48, 13.04, 23.98, 7.08, 6.74),
    ("4-5", 8.39, 9.06, 12.11, 3.89, 1.28),
    ("8-1", 9.48, 10.79, 13.73, 13.08, 1.90),
    ("0-9", 9.19, 9.88, 13.43, 3.07, 1.61),
]
PAPER_TABLE_II = [  # route, time ours s, DryVR s, OVs ours, DryVR, area ours km2, DryVR km2 (Table II)
    ("0-2", 88.01, 424.51, 15, 27, 0.045, 0.032),
    ("6-4", 86.04, 498.43, 16, 28, 0.045, 0.028),
    ("4-5", 49.19, 286.61, 11, 20, 0.043, 0.055),
    ("8-1", 67.53, 320.56, 13, 23, 0.044, 0.057),
    ("0-9", 50.62, 302.76, 12, 21, 0.044, 0.037),
]


def bar(total: int, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, dynamic_ncols=True)


def table_output(
    script: str, cache: Path, rerun: bool, allow_run: bool, timeout_s: float, extra: list[str]
) -> str | None:
    """The stdout of ``benchmarks/<script>``, cached in ``cache``."""
    if cache.exists() and not rerun:
        return cache.read_text()
    if not allow_run:
        return None
    path = REPO / "benchmarks" / script
    if not path.exists():
        return None
    try:
        out = subprocess.run(
            [sys.executable, str(path), *extra], cwd=REPO, capture_output=True, text=True, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        return f"({script} did not finish within {timeout_s:.0f} s)"
    text = (
        out.stdout
        if out.returncode == 0
        else f"({script} exited {out.returncode})\n{out.stdout}\n{out.stderr[-2000:]}"
    )
    cache.write_text(text)
    return text


# -------------------------------------------------------------------- figures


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


# -------------------------------------------------------------------- markdown


def md_table(header: list[str], rows: list[list[Any]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def fmt(x: Any, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec)


def _milestone(summary: dict[str, Any], n: str) -> Any:
    return summary["milestones"].get(n, {}).get("attempts", "-")


def fleet_sentence(v: dict[str, Any] | None) -> str:
    """The verification fleet, described from the parameters the run used (never a fixed sentence)."""
    if not v:
        return "_no verification in this run_"
    if v.get("model_sentence"):
        return str(v["model_sentence"]) + "."
    from app.verification.flights import FlightModel

    names = set(FlightModel.__dataclass_fields__)
    return FlightModel(**{k: x for k, x in (v.get("model") or {}).items() if k in names}).describe() + "."


def free_sentence(vf: dict[str, Any] | None, v: dict[str, Any] | None = None) -> str:
    if not vf:
        return ""
    mk, mf = (v or {}).get("model") or {}, vf.get("model") or {}
    diff = [f"{k} {mk.get(k)} -> {mf.get(k)}" for k in sorted(set(mk) | set(mf)) if mk.get(k) != mf.get(k)]
    return (
        f" The same contracts flown again by {fleet_sentence(vf)} Inside their own valid OV: "
        f"{100 * vf['inside_share']:.3f} % ({vf['samples_outside_own_ov']} of {vf['samples']} samples "
        "outside)." + (f" The two fleets' parameters differ in: {'; '.join(diff)}." if mk and mf else "")
    )


def speeds(c: dict[str, Any]) -> str:
    lo, hi = c.get("speeds_mps") or ("?", "?")
    return f"{lo:g}-{hi:g}" if isinstance(lo, float | int) else f"{lo}-{hi}"


PAPER_WINDOW_S = 300.0  # the paper's departure window (section VI-C)
PAPER_CONTRACTS = 31  # contracts in the paper's congested run
TUNING_SEED = 2024  # the seed the service's settings were chosen on (issue 13); not among the reported


def _pct(share: float | None, digits: int = 3) -> str:
    return "-" if share is None else f"{100 * share:.{digits}f} %"


def seeds_section(runs: dict[str, dict[str, Any]]) -> str:
    """Congested runs on several seeds (settings chosen on another), both verification fleets."""
    if not runs:
        return ""
    rows = []
    for name, c in runs.items():
        s, v, vf = c["summary"], c.get("verification") or {}, c.get("verification_free") or {}
        rows.append(
            [
                name,
                c["config"]["seed"],
                f"{c['config']['window_s']:.0f}",
                s["placed_in_window"],
                f"{s['attempts']} / {s['dropped']}" if "attempts" in s else "-",
                fmt(s.get("mean_plan_s_placed")),
                fmt(s.get("mean_ov_s_placed")),
                fmt(s["mean_wall_s_per_placed"]),
                fmt(s.get("p95_wall_s_per_placed")),
                f"{_pct(v.get('inside_share'))} ({v['samples_outside_own_ov']} of {v['samples']} outside)"
                if "samples" in v
                else _pct(v.get("inside_share")),
                _pct(vf.get("inside_share")),
                v.get("intersecting_contract_pairs", "-"),
                v.get("nfz_incursion_samples", "-"),
                fmt(v.get("min_horizontal_separation_m"), ".1f"),
                f"{_pct(v['one_shot_rate'], 1)} ({v['accepted_first_contract']}/{v['accepted']})"
                if v.get("one_shot_rate") is not None
                else "-",
            ]
        )
    header = [
        "run",
        "seed",
        "window s",
        "placed",
        "tried / dropped",
        "plan s",
        "OV s",
        "wall s",
        "p95 wall s",
        "inside own OV (schedule keeping)",
        "inside own OV (free flight)",
        "intersecting pairs",
        "NFZ samples",
        "min sep m",
        "one-shot (of accepted)",
    ]
    first = next(iter(runs.values()))
    text = (
        f"## Congested runs on {len(runs)} seeds\n\nThe service's settings were chosen on seed "
        f"{TUNING_SEED}; these runs use other seeds. Verification fleets: "
        + fleet_sentence(first.get("verification"))
        + (
            " Free-flight variant: " + fleet_sentence(first.get("verification_free"))
            if first.get("verification_free")
            else ""
        )
        + "\n\n"
    )
    return text + md_table(header, rows) + "\n"


def window_sentence(c: dict[str, Any]) -> str:
    """The run's window against the paper's, from the run's own parameters."""
    w = float(c["window_s"])
    if abs(w - PAPER_WINDOW_S) < 1e-6:
        return f"the paper's {PAPER_WINDOW_S:.0f}-s window"
    return (
        f"a {w:.0f}-s window, {'shorter' if w < PAPER_WINDOW_S else 'longer'} than the paper's "
        f"{PAPER_WINDOW_S:.0f} s (chosen for run time on this shared 2-core machine; "
        f"`python benchmarks/report.py --rerun-congested --congested-window-s {PAPER_WINDOW_S:.0f}` "
        "runs the paper's window)"
    )


def congested_section(cong: dict[str, Any], figs: dict[str, str] | None, title: str) -> str:
    s, v, c = cong["summary"], cong.get("verification") or {}, cong["config"]
    full = abs(float(c["window_s"]) - PAPER_WINDOW_S) < 1e-6
    rows = [
        [
            f"contracts placed in the {c['window_s']:g}-s window",
            s["placed_in_window"],
            ">= 100" if full else "(>= 100 is for 300 s)",
            f"{PAPER_CONTRACTS} in {PAPER_WINDOW_S:.0f} s",
        ],
        ["intents tried / dropped / errors", f"{s['attempts']} / {s['dropped']} / {s['errors']}", "", ""],
        ["stopped by", s["stop"], "saturation", f"{PAPER_CONTRACTS} reached"],
        [
            "intents tried to reach 31 / 100 placed",
            f"{_milestone(s, '31')} / {_milestone(s, '100')}",
            "",
            "",
        ],
        ["mean planning s per placed contract", fmt(s["mean_plan_s_placed"]), "", ""],
        ["mean OV s per placed contract", fmt(s["mean_ov_s_placed"]), "", ""],
        [
            "**mean wall s per placed contract (planning + OV)**",
            fmt(s["mean_wall_s_per_placed"]),
            "<= 3",
            '~180 ("around 3 minutes")',
        ],
        ["p95 wall s per placed contract", fmt(s["p95_wall_s_per_placed"]), "", ""],
        ["run wall time / placed contracts (s)", fmt(s["elapsed_s_per_placed"]), "", ""],
    ]
    if v:
        d = v.get("outside_diagnostics") or {}
        gap = d.get("footprint_gap_m") or {}
        rows += [
            ["verification: aircraft / position samples", f"{v['aircraft']} / {v['samples']}", "", ""],
            [
                "**samples inside their own valid OV** (schedule keeping)",
                f"{100 * v['inside_share']:.3f} % ({v['samples_outside_own_ov']} outside)",
                "100 %",
                "100 %",
            ],
            [
                "outside: no valid OV / altitude / footprint",
                f"{d.get('no_valid_ov', '-')} / {d.get('altitude', '-')} / {d.get('footprint', '-')}",
                "",
                "",
            ],
            [
                "outside footprint by (m): median / max",
                f"{fmt(gap.get('median'), '.2f')} / {fmt(gap.get('max'), '.2f')}",
                "",
                "",
            ],
            [
                "**pairs of contracts with intersecting published Volume4Ds**",
                f"{v['intersecting_contract_pairs']} ({v['intersecting_volume_pairs']} volume pairs)",
                "0",
                "0",
            ],
            [
                "**NFZ incursions** (flown samples / planned routes)",
                f"{v['nfz_incursion_samples']} / {v['routes_crossing_nfz']}",
                "0",
                "0",
            ],
            [
                "min horizontal separation between contracts (m)",
                fmt(v["min_horizontal_separation_m"], ".1f"),
                "",
                "",
            ],
            [
                "**one-shot rate** (accepted on the first contract, of accepted)",
                f"{100 * v['one_shot_rate']:.1f} % ({v['accepted_first_contract']}/{v['accepted']})"
                if v["one_shot_rate"] is not None
                else "-",
                ">= 99 %",
                "",
            ],
            [
                "first contract accepted, of all planned intents that got a contract",
                f"{100 * v['first_contract_rate']:.1f} % ({v['accepted_first_contract']}/{v['contracted']})"
                if v.get("first_contract_rate") is not None
                else "-",
                "",
                "",
            ],
        ]
    vf = cong.get("verification_free")
    if vf:
        rows.append(
            [
                "samples inside their own valid OV, free flight (no schedule keeping)",
                f"{100 * vf['inside_share']:.3f} % ({vf['samples_outside_own_ov']} outside)",
                "not promised",
                "",
            ]
        )
    per = [
        [
            r["attempt"],
            f"{r['origin']}-{r['destination']}",
            f"{r['cruise_speed_mps']:.1f}",
            f"{r['requested_offset_s']:.0f}",
            r["departure"][11:19] if r.get("departure") else "-",
            r["state"],
            r.get("replans", "-"),
            fmt(r["plan_s"]),
            fmt(r.get("ov_s")),
        ]
        for r in cong["records"]
    ]
    density = c["rate_per_s"] / c["paper_rate_per_s"]
    text = f"""## {title} (the paper's section VI-C at {density:.1f}x its request rate)

Run against the service over HTTP (`benchmarks/congested.py --start-service --window-s {c["window_s"]:g}
--seed {c["seed"]}`, one API and one worker): window start {c["window_start"]}, {window_sentence(c)},
Poisson requests at {c["rate_per_s"]:.3f}/s (the paper: {c["paper_rate_per_s"]}/s),
vertiport pairs uniform, cruise speeds uniform {speeds(c)} m/s,
Monte-Carlo settings {json.dumps(c["monte_carlo"])} (otherwise the service's defaults),
the service's 30-s shift scheduler inside the window, rejected intents dropped and redrawn, seed {c["seed"]}.

{md_table(["metric", "ours", "target", "paper"], rows)}

The verification (`app/verification/flights.py`) flew every accepted contract at once in BlueSky:
{fleet_sentence(v)}{free_sentence(vf, v)}
"""
    if figs:
        text += "".join(f"\n![{k}]({f})\n" for k, f in figs.items())
    text += f"""
<details><summary>Every intent of the seed-{c["seed"]} run (attempt, pair, speed m/s, requested offset s,
departure, state, re-plans, planning s, OV s)</summary>

{md_table(["#", "pair", "v", "req", "departure", "state", "replans", "plan s", "OV s"], per)}

</details>
"""
    return text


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


def run_congested(seed: int, window_s: float, out: Path, timeout_s: float) -> None:
    """One congested run on a throwaway local service; its stdout kept beside its JSON."""
    cmd = [
        "benchmarks/congested.py",
        "--start-service",
        "--window-s",
        f"{window_s:g}",
        "--seed",
        str(seed),
        "--output",
        str(out.relative_to(REPO)),
    ]
    print(f"report: running python {' '.join(cmd)}", file=sys.stderr)
    try:
        r = subprocess.run(
            [sys.executable, *cmd], cwd=REPO, stdout=subprocess.PIPE, text=True, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        print(f"report: congested seed {seed} did not finish within {timeout_s:.0f} s", file=sys.stderr)
        return
    head = f"python {' '.join(cmd[:-2])} (exit {r.returncode})\n"
    out.with_suffix(".txt").write_text(head + r.stdout)


SCALING_HEADER = [
    "stored",
    "plan p50 ms",
    "plan p95 ms",
    "contracts/s (1 worker)",
    "OV mean s",
    "accepted",
    "rejected",
]


def scaling_section(sc: dict[str, Any]) -> str:
    rows = [
        [
            r["stored"],
            fmt(r.get("plan_p50_ms"), ".0f"),
            fmt(r.get("plan_p95_ms"), ".0f"),
            fmt(r.get("contracts_per_s"), ".3f"),
            fmt(r.get("ov_mean_s"), ".2f"),
            r.get("accepted", "-"),
            r.get("rejected", "-"),
        ]
        for r in sc["levels"]
    ]
    return f"""## Scaling: planning latency and OV throughput against stored contracts

`benchmarks/scaling.py` ({sc.get("method", "")}; `scaling.json`, its stdout in `scaling.txt`).

{md_table(SCALING_HEADER, rows)}

![scaling](scaling.png)
"""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="write benchmarks/results/REPORT.md")
    p.add_argument("--rerun-tables", action="store_true", help="re-run route_table.py and ov_table.py")
    p.add_argument("--rerun-congested", action="store_true", help="re-run the congested runs now")
    p.add_argument("--rerun-scaling", action="store_true", help="re-run scaling.py now (long)")
    p.add_argument("--no-run", action="store_true", help="only use results that exist")
    p.add_argument("--timeout-s", type=float, default=1800)
    p.add_argument("--route-args", default="--rrt-runs 3", help="arguments of route_table.py")
    p.add_argument("--ov-args", default="", help="arguments of ov_table.py")
    p.add_argument(
        "--scaling-args", default="--levels 0,300,1000,2000,5000 --probes 8", help="arguments of scaling.py"
    )
    p.add_argument(
        "--congested-seeds",
        default="1,2,3,4:300",
        help="seeds of the congested runs, each N (window --congested-window-s) or N:window_s",
    )
    p.add_argument("--figure-seed", type=int, default=4, help="the run drawn in the figures")
    p.add_argument("--congested-window-s", type=float, default=120.0, help="their window (paper: 300)")
    args = p.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    spec = [x.strip().split(":") for x in args.congested_seeds.split(",") if x.strip()]
    windows = {int(x[0]): float(x[1]) if len(x) > 1 else args.congested_window_s for x in spec}
    seeds = list(windows)
    steps = bar(5 + len(seeds), "report")

    run_ok = not args.no_run
    t1 = table_output(
        "route_table.py",
        RESULTS / "route_table.txt",
        args.rerun_tables,
        run_ok,
        args.timeout_s,
        args.route_args.split(),
    )
    steps.update(1)
    t2 = table_output(
        "ov_table.py",
        RESULTS / "ov_table.txt",
        args.rerun_tables,
        run_ok,
        args.timeout_s,
        args.ov_args.split(),
    )
    cross = table_output(
        "ov_crosscheck.py", RESULTS / "ov_crosscheck.txt", args.rerun_tables, run_ok, args.timeout_s, []
    )
    loads = {
        script: table_output(
            script, RESULTS / f"{script[:-3]}.txt", args.rerun_tables, run_ok, args.timeout_s, []
        )
        for script in ("planner_load.py", "service_load.py")
    }
    steps.update(1)
    seed_runs: dict[str, dict[str, Any]] = {}
    for seed in seeds:
        path = RESULTS / f"congested_seed{seed}.json"
        if (args.rerun_congested or not path.exists()) and run_ok:
            run_congested(seed, windows[seed], path, args.timeout_s)
        if path.exists():
            seed_runs[f"seed {seed}"] = json.loads(path.read_text())
        steps.update(1)
    missing = [s for s in seeds if f"seed {s}" not in seed_runs]
    figs = {
        "departures": "departures.png",
        "airspace": "airspace.png",
        "route and OVs": "route_ovs.png",
        "timings": "timings.png",
    }
    detail = ""
    if seed_runs:
        first_seed = (
            args.figure_seed
            if f"seed {args.figure_seed}" in seed_runs
            else next(s for s in seeds if f"seed {s}" in seed_runs)
        )
        cong = seed_runs[f"seed {first_seed}"]
        drawn: dict[str, str] = {}
        figure_departures(cong, RESULTS / figs["departures"])
        figure_timings(cong, RESULTS / figs["timings"])
        drawn["departures"], drawn["timings"] = figs["departures"], figs["timings"]
        data = figure_input(RESULTS / f"congested_seed{first_seed}.json")
        if data:
            figure_airspace(data, RESULTS / figs["airspace"])
            figure_route_ovs(data, RESULTS / figs["route and OVs"])
            drawn["airspace"], drawn["route and OVs"] = figs["airspace"], figs["route and OVs"]
        detail = congested_section(cong, drawn, f"The seed-{first_seed} run in detail, with the figures")
        detail += "".join(
            "\n" + congested_section(c, None, f"The {name} run")
            for name, c in seed_runs.items()
            if c is not cong
        )
    steps.update(1)
    sc_path = RESULTS / "scaling.json"
    if args.rerun_scaling and run_ok:
        cmd = ["benchmarks/scaling.py", "--start-service", *args.scaling_args.split()]
        r = subprocess.run([sys.executable, *cmd], cwd=REPO, stdout=subprocess.PIPE, text=True, check=False)
        (RESULTS / "scaling.txt").write_text(f"python {' '.join(cmd)} (exit {r.returncode})\n{r.stdout}")
    sc = json.loads(sc_path.read_text()) if sc_path.exists() else None
    steps.update(1)

    parts = [
        "# Results report",
        f"Generated by `make report` on {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')} on a 2-core "
        "machine (shared with other work while the runs were made, so wall times are upper bounds). "
        "Numbers are those printed by the benchmarks, read from the files named in each section; the "
        "paper's are from Thompson, Xu and Wei. Each speed-up names what it divides by.",
        "## Table I: route planning (paper) and ours",
        md_table(
            ["route", "direct km", "A* km", "RRT km", "A* s", "RRT s"],
            [
                [r[0], f"{r[1]:.2f}", f"{r[2]:.2f}", f"{r[3]:.2f}", f"{r[4]:.2f}", f"{r[5]:.2f}"]
                for r in PAPER_TABLE_I
            ],
        ),
        "Ours, as printed by `benchmarks/route_table.py` (`route_table.txt`):",
        f"```\n{t1.strip()}\n```" if t1 else "_not run (benchmarks/route_table.py)_",
        "## Table II: OV generation (paper) and ours",
        md_table(
            [
                "route",
                "time ours s",
                "time DryVR s",
                "OVs ours",
                "OVs DryVR",
                "area ours km2",
                "area DryVR km2",
            ],
            [[r[0], r[1], r[2], r[3], r[4], r[5], r[6]] for r in PAPER_TABLE_II],
        ),
        "Ours, as printed by `benchmarks/ov_table.py` (`ov_table.txt`):",
        f"```\n{t2.strip()}\n```" if t2 else "_not run (benchmarks/ov_table.py)_",
        "Cross-check of Table II by the independent verification module (`benchmarks/ov_crosscheck.py`, "
        "`ov_crosscheck.txt`):",
        f"```\n{cross.strip()}\n```" if cross else "_not run (benchmarks/ov_crosscheck.py)_",
        "## Planning and the service under load",
        *(
            f"`benchmarks/{script}` (`{script[:-3]}.txt`):\n\n```\n{text.strip()}\n```"
            if text
            else f"_not run (benchmarks/{script})_"
            for script, text in loads.items()
        ),
        seeds_section(seed_runs),
        "_congested runs not on this machine and not run: seeds "
        + ", ".join(str(s) for s in missing)
        + " (benchmarks/congested.py)_"
        if missing
        else "",
        detail,
        scaling_section(sc)
        + (
            f"\nAs printed (`scaling.txt`):\n\n```\n{(RESULTS / 'scaling.txt').read_text().strip()}\n```\n"
            if (RESULTS / "scaling.txt").exists()
            else ""
        )
        if sc
        else "## Scaling\n\n_not re-run for this report (`benchmarks/scaling.py` is long; "
        "`python benchmarks/report.py --rerun-scaling` runs it). Its last run, with the code of commit "
        "fd0dbb0 (before issue 13), is in `git show fd0dbb0:benchmarks/results/REPORT.md`; "
        "`scaling.png` is that run's figure._",
        "See docs/experiments.md for how to read this report and the map, and for capacity planning.",
    ]
    (RESULTS / "REPORT.md").write_text("\n\n".join(x for x in parts if x) + "\n")
    steps.update(1)
    steps.close()
    print(f"wrote {RESULTS / 'REPORT.md'}")
    return 0


if __name__ == "__main__":
    t = time.perf_counter()
    rc = main()
    print(f"report: {time.perf_counter() - t:.1f} s", file=sys.stderr)
    sys.exit(rc)
