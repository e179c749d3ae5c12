"""BlueSky engine CPU, this code against another checkout, interleaved: the same jobs, the same traces?

    python benchmarks/bluesky_engine_ab.py --code PATH [--contracts 32] [--rounds 3] [--airspace metro]

The Monte-Carlo jobs of ``--contracts`` metro service contracts (the flights and seeds of
``benchmarks/batch_contracts.py``) are flown as one run by a BlueSky engine in a fresh process (its
start-up and a warm-up run of the first job not counted), alternately with this tree's ``app`` and with
the one at ``--code``, ``--rounds`` times each. Each run prints the engine process's CPU seconds for the
run (``time.process_time``) and a SHA-256 digest of every trace field of every job (t, x, y, alt,
active, tas, chunk, cohort: the bytes of the arrays). The table gives each code's CPU seconds per run
(min and median over the rounds: interleaving and the minimum keep a shared machine's load out of
the comparison as far as they can) and whether every run of both codes produced the same digest
(the traces identical bit for bit). The machine's load average is printed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FIELDS = ("t", "x", "y", "alt", "active", "tas", "chunk", "cohort")


def one_run(args) -> dict:
    """This process's ``app``: fly the jobs once (after a warm-up), CPU seconds and the traces' digest."""
    import numpy as np

    sys.path.insert(0, str(REPO / "benchmarks"))
    import batch_contracts as bc

    from app.adapters.bluesky import default_cache_dir
    from app.adapters.bluesky_engine import Engine, Payload
    from app.domain.airspace import load_scenario
    from app.domain.contracts.simulation import SimulationJob
    from app.services.operations.monte_carlo import default_contract_mode
    from app.settings import load_settings

    st = load_settings()
    airspace = load_scenario(bc.airspace_path(args.airspace))
    flights, _ = bc.plan_flights(airspace, st, args.contracts, args.seed)
    jobs = [
        Payload.of(SimulationJob.from_route(f[1], airspace.frame, default_contract_mode(st, f[3]).settings))
        for f in flights
    ]
    engine = Engine(default_cache_dir())
    engine.simulate(jobs[:1])  # warm-up: the frame's fast conversion, first-run caches
    c0 = time.process_time()
    out = engine.simulate(jobs)
    cpu = time.process_time() - c0
    h = hashlib.sha256()
    for tr in out:
        for f in FIELDS:
            h.update(np.ascontiguousarray(getattr(tr, f)).tobytes())
    import app

    return {"cpu_s": cpu, "digest": h.hexdigest(), "app": str(Path(app.__file__).parents[1]), "n": len(jobs)}


def run_code(code: Path, args) -> dict:
    cmd = [sys.executable, __file__, "--one", "--contracts", str(args.contracts), "--seed", str(args.seed)]
    cmd += ["--airspace", args.airspace]
    env = {**os.environ, "PYTHONPATH": str(code), "BATCH_CONTRACTS_CODE": str(code)}
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True, cwd=REPO).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--code", type=Path, help="the other checkout")
    ap.add_argument("--contracts", type=int, default=32)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--airspace", default="metro")
    ap.add_argument("--one", action="store_true", help="one run with this process's app (internal)")
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one_run(args)))
        return 0
    if args.code is None:
        ap.error("--code is required")
    codes = [("this tree", REPO), (args.code.resolve().name, args.code.resolve())]
    load0 = os.getloadavg()
    runs: dict[str, list[dict]] = {name: [] for name, _ in codes}
    for r in range(args.rounds):
        for name, code in codes:
            res = run_code(code, args)
            runs[name].append(res)
            print(
                f"round {r + 1}, {name} ({res['app']}): {res['cpu_s']:.2f} s CPU, digest {res['digest'][:16]}"
            )
    load1 = os.getloadavg()
    n = runs[codes[0][0]][0]["n"]
    print()
    print(
        f"{n} metro service contracts' Monte-Carlo jobs in one engine run, {args.rounds} rounds interleaved;"
        f" load average before {load0[0]:.2f}, after {load1[0]:.2f} (2 cores)"
    )
    print()
    print("| code | CPU s per run: min | median | ms per contract (min) | runs |")
    print("|---|---|---|---|---|")
    for name, _ in codes:
        cpus = [x["cpu_s"] for x in runs[name]]
        print(
            f"| {name} | {min(cpus):.2f} | {statistics.median(cpus):.2f} | {1000 * min(cpus) / n:.0f} "
            f"| {', '.join(f'{c:.2f}' for c in cpus)} |"
        )
    a, b = (min(x["cpu_s"] for x in runs[name]) for name, _ in codes)
    digests = {x["digest"] for rs in runs.values() for x in rs}
    print()
    print(f"CPU ratio (min), this tree / {codes[1][0]}: {a / b:.2f}")
    print(f"traces identical across every run of both codes: {'yes' if len(digests) == 1 else 'NO'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
