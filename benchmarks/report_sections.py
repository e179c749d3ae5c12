"""The report's markdown: tables, the sentences stating each model from the parameters a run used
(never fixed sentences), the congested runs' sections and the scaling section."""

from __future__ import annotations

import json
from typing import Any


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
