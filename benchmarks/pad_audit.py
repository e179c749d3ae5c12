"""An independent audit of vertiport pad bookings against a running service (HTTP only).

Two views, checked separately:

* **slots**: ``GET /vertiports/{id}/slots`` over the run's span. A double booking is two slots on one pad
  of one vertiport whose ``[start, end)`` ranges overlap.
* **contracts**: the Accepted operations themselves (``GET /operations/{id}``: departure and the ETA band
  at the last waypoint). Each take-off holds a pad over ``[departure, departure + movement_s)``, each
  landing over ``[eta_early, eta_late + movement_s)``; a double booking is a moment when more movements
  are in progress at a vertiport than it has pads (a sweep over the interval ends). It also counts the
  Accepted operations whose movements have no slot in the slots view.

Times POSIX seconds. Used by ``benchmarks/congested.py --pads``.
"""

from __future__ import annotations

from collections import defaultdict
from datetime import datetime
from typing import Any


def _t(s: str) -> float:
    return datetime.fromisoformat(s.replace("Z", "+00:00")).timestamp()


def overlapping_pairs(slots: list[tuple[int, float, float]]) -> int:
    """Pairs of (pad, start, end) on one pad whose half-open ranges overlap."""
    by_pad: dict[int, list[tuple[float, float]]] = defaultdict(list)
    for pad, a, b in slots:
        by_pad[pad].append((a, b))
    n = 0
    for spans in by_pad.values():
        spans.sort()
        for i, (_, b) in enumerate(spans):
            for c, _ in spans[i + 1 :]:
                if c >= b:
                    break
                n += 1
    return n


def excess(intervals: list[tuple[float, float]], pads: int) -> int:
    """How far the number of movements in progress at once rises above ``pads`` (0: never)."""
    events = sorted(
        [(a, 1) for a, _ in intervals] + [(b, -1) for _, b in intervals], key=lambda e: (e[0], e[1])
    )
    now = peak = 0
    for _, step in events:
        now += step
        peak = max(peak, now)
    return max(0, peak - pads)


def audit(http: Any, accepted_ids: list[str], time_start: float, time_end: float) -> dict[str, Any]:
    """The audit's figures: double bookings in each view, movements without a slot."""
    ports = {v["id"]: v for v in http.get("/vertiports").json()["vertiports"]}
    q = {"time_start": _iso(time_start), "time_end": _iso(time_end)}
    slot_pairs = 0
    slots_seen = 0
    slot_keys: set[tuple[str, str, float]] = set()
    for vid in ports:
        r = http.get(f"/vertiports/{vid}/slots", params=q)
        r.raise_for_status()
        slots = r.json()["slots"]
        slots_seen += len(slots)
        slot_pairs += overlapping_pairs([(s["pad"], _t(s["time_start"]), _t(s["time_end"])) for s in slots])
        slot_keys |= {(vid, s["movement"], round(_t(s["time_start"]), 3)) for s in slots}
    moves: dict[str, list[tuple[float, float]]] = defaultdict(list)
    unslotted = 0
    for op_id in accepted_ids:
        op = http.get(f"/operations/{op_id}").json()
        dep, last = _t(op["departure"]), op["etas"][-1]
        o, d = op["origin"].get("vertiport"), op["destination"].get("vertiport")
        if o in ports:
            moves[o].append((dep, dep + float(ports[o]["movement_s"])))
            unslotted += (o, "departure", round(dep, 3)) not in slot_keys
        if d in ports:
            a = _t(last["eta_early"])
            moves[d].append((a, _t(last["eta_late"]) + float(ports[d]["movement_s"])))
            unslotted += (d, "arrival", round(a, 3)) not in slot_keys
    over = {vid: excess(iv, int(ports[vid]["pads"])) for vid, iv in moves.items()}
    return {
        "vertiports": len(ports),
        "slots": slots_seen,
        "double_bookings_slots": slot_pairs,
        "double_bookings_contracts": sum(over.values()),
        "movements_without_slot": unslotted,
        "busiest": max(((len(iv), vid) for vid, iv in moves.items()), default=(0, None)),
    }


def _iso(t: float) -> str:
    from datetime import UTC

    return datetime.fromtimestamp(t, UTC).isoformat().replace("+00:00", "Z")


# ---- the congested benchmark's --pads option ------------------------------------------------------------


def add_arguments(p: Any) -> None:
    """``--pads N`` (every vertiport gets N pads) and ``--movement-s``; without ``--pads`` a service
    started by ``--start-service`` runs with ``PLANNING_PADS=false`` (the same run without pads)."""
    p.add_argument("--pads", type=int, default=None, help="pads per vertiport (default: no pad scheduling)")
    p.add_argument("--movement-s", type=float, default=60.0, help="seconds one movement holds a pad (--pads)")


def scenario(doc: dict[str, Any], args: Any) -> dict[str, Any]:
    """The scenario with ``args.pads`` pads and ``args.movement_s`` on every vertiport (as is without)."""
    if args.pads is None:
        return doc
    for f in doc.get("features", []):
        if f.get("properties", {}).get("kind") == "vertiport":
            f["properties"].update(pads=args.pads, movement_s=args.movement_s)
    return doc


def service_env(args: Any) -> dict[str, str]:
    return {"PLANNING_PADS": "true" if args.pads is not None else "false"}


def rows(out: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """The congested table's p50 planning time (POST latency: the figure with and without pads are
    compared on) and its pad rows (none without --pads)."""
    s = out["summary"]
    p50 = [f"{x:.3f}" if x is not None else "-" for x in (s["p50_plan_s_all"], s["p50_plan_s_placed"])]
    load = " / ".join(f"{x:.1f}" for x in out["config"].get("load_average", ()))
    head = [
        ("p50 planning s (all / placed)", " / ".join(p50), "", ""),
        ("load average 1/5/15 min", load, "", ""),
    ]
    a = out.get("pads")
    if not a:
        return head
    return head + [
        (
            "pads per vertiport / movement s",
            f"{out['config']['pads']} / {out['config']['movement_s']:g}",
            "",
            "-",
        ),
        ("pad slots booked (GET .../slots)", f"{a['slots']}", "", "-"),
        (
            "double bookings: slots / contracts",
            f"{a['double_bookings_slots']} / {a['double_bookings_contracts']}",
            "0",
            "-",
        ),
        ("accepted movements without a slot", f"{a['movements_without_slot']}", "0", "-"),
    ]
