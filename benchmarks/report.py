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
import json
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
sys.path.insert(0, str(REPO))  # run as a script from a checkout: benchmarks/ is a package

from benchmarks.report_figures import (  # noqa: E402
    figure_airspace,
    figure_departures,
    figure_input,
    figure_route_ovs,
    figure_timings,
)
from benchmarks.report_sections import congested_section, md_table, scaling_section, seeds_section  # noqa: E402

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
