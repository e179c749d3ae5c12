"""What ``python -m app fly`` measured: each flight as the client saw it, its alarms as the service
recorded them, the HTTP traffic, and the printed summary.

**False alarms are counted from the operation's event history** (``GET /operations/{id}/events``,
read after the flight), not from the telemetry answers: the history holds every state change from the
activation on, also those the worker's janitor made between two posts. Every change of a flight
from Activated to Nonconforming or Contingent is an alarm; on a flight not deviated, or before its
deviation began (the time of the first violation the service named with it), it is a false one. Its
phase is the violation's: "pad" (before the departure, or not departed) or "air". Times POSIX
seconds (the flight's simulated clock).
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

OFF_NOMINAL = ("Nonconforming", "Contingent")


def _pct(xs: list[float], q: float) -> float | None:
    if not xs:
        return None
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))]


def _parse(value: str) -> float:
    return datetime.fromisoformat(value.replace("Z", "+00:00")).timestamp()


@dataclass(frozen=True)
class Alarm:
    """One change of a flight from Activated to off-nominal, from its event history."""

    to: str
    time: float | None  # the first violation named with it (simulated s); None: none named
    phase: str  # "pad" or "air"
    reason: str | None


@dataclass
class Flight:
    """What the client knows and saw of one operation."""

    id: str
    ovn: str
    departure: float
    state: str
    deviation: Any = None
    activated: bool = False
    ended: bool = False
    states: list[tuple[float, str]] = field(default_factory=list)  # (sim time of the batch end, state)
    first_flagged: float | None = None  # first report the service flagged after the deviation began
    detected_at: float | None = None
    change_latency_s: list[float] = field(default_factory=list)
    alarms: list[Alarm] = field(default_factory=list)  # from the event history, read after the flight

    @property
    def deviation_start(self) -> float | None:
        return None if self.deviation is None else self.departure + self.deviation.start_s

    @property
    def false_alarms(self) -> list[Alarm]:
        start = self.deviation_start
        return [a for a in self.alarms if start is None or a.time is None or a.time < start]


def alarms_of(events: list[dict[str, Any]], departure: float) -> list[Alarm]:
    """The Activated -> Nonconforming / Contingent changes in one operation's events (oldest first),
    each with the first violation of the ``conformance`` event recorded with it."""
    out: list[Alarm] = []
    for k, e in enumerate(events):
        p = e.get("payload") or {}
        if e.get("kind") != "state" or p.get("from") != "Activated" or p.get("to") not in OFF_NOMINAL:
            continue
        violation = None
        for later in events[k + 1 :]:
            if later.get("kind") == "state":
                break
            if later.get("kind") == "conformance" and later["payload"].get("violations"):
                violation = later["payload"]["violations"][0]
                break
        t = None if violation is None else float(violation["time"])
        phase = (violation or {}).get("phase") or ("pad" if t is not None and t < departure else "air")
        out.append(Alarm(p["to"], t, phase, p.get("reason")))
    return out


@dataclass
class Traffic:
    """What the client's HTTP posts measured, collected by the posting threads under ``lock``."""

    reports_posted: int = 0
    pad_reports_posted: int = 0
    batches: int = 0
    rejected_batches: int = 0
    post_latency_s: list[float] = field(default_factory=list)
    lag_s: list[float] = field(default_factory=list)  # how late each post went out, wall s
    errors: list[str] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)


@dataclass
class Summary:
    """One run of the client: every flight as the client saw it, the traffic, and the wall time (s).
    The outcome figures (detections, false alarms, delays) are derived from the flights."""

    flights: list[Flight]
    traffic: Traffic
    wall_s: float = 0.0

    @property
    def errors(self) -> list[str]:
        return self.traffic.errors

    def to_dict(self) -> dict[str, Any]:
        def ms(x: float | None) -> float | None:
            return None if x is None else round(1000 * x, 1)

        deviated = [f for f in self.flights if f.deviation is not None]
        detected = [f for f in deviated if f.detected_at is not None]
        delays = [
            f.first_flagged - (f.departure + f.deviation.start_s)
            for f in detected
            if f.first_flagged is not None
        ]
        false = [a for f in self.flights for a in f.false_alarms]
        changes = [dt for f in self.flights for dt in f.change_latency_s]
        t = self.traffic
        return {
            "flights": len(self.flights),
            "deviated": len(deviated),
            "detected": len(detected),
            "detected_share": (len(detected) / len(deviated)) if deviated else None,
            "false_alarms": len(false),
            "false_alarms_pad": sum(a.phase == "pad" for a in false),
            "false_alarms_air": sum(a.phase != "pad" for a in false),
            "false_alarm_reasons": sorted({a.reason or "-" for a in false})[:10],
            "nonconforming_events_nominal": sum(len(f.alarms) for f in self.flights if f.deviation is None),
            "ended": sum(f.ended for f in self.flights),
            "reports_posted": t.reports_posted,
            "pad_reports_posted": t.pad_reports_posted,
            "batches": t.batches,
            "rejected_batches": t.rejected_batches,
            "wall_s": round(self.wall_s, 1),
            "ingest_reports_per_s": round(t.reports_posted / self.wall_s, 1) if self.wall_s else None,
            "post_p50_ms": ms(_pct(t.post_latency_s, 50)),
            "post_p95_ms": ms(_pct(t.post_latency_s, 95)),
            "lag_p95_s": _round(_pct(t.lag_s, 95)),
            "lag_max_s": _round(max(t.lag_s) if t.lag_s else None),
            "detection_delay_p50_s": _round(_pct(delays, 50)),
            "detection_delay_p95_s": _round(_pct(delays, 95)),
            "detection_delay_max_s": _round(max(delays) if delays else None),
            "state_change_p95_ms": ms(_pct(changes, 95)),
            "state_change_max_ms": ms(max(changes) if changes else None),
            "errors": t.errors[:10],
        }


def _round(x: float | None) -> float | None:
    return None if x is None else round(x, 1)


def print_summary(out: dict[str, Any]) -> None:
    rows = [
        ("flights", out["flights"]),
        ("ended on arrival", out["ended"]),
        ("deviations injected", out["deviated"]),
        ("deviations detected", f"{out['detected']} ({_share(out['detected_share'])})"),
        (
            "false Nonconforming (pad / air), from the events",
            f"{out['false_alarms']} ({out['false_alarms_pad']} / {out['false_alarms_air']})",
        ),
        ("detection delay p50 / p95 / max (sim s)", _triple(out, "detection_delay")),
        (
            "post -> state change p95 / max (ms)",
            f"{out['state_change_p95_ms']} / {out['state_change_max_ms']}",
        ),
        ("reports posted (on the pad)", f"{out['reports_posted']} ({out['pad_reports_posted']})"),
        ("batches (rejected)", f"{out['batches']} ({out['rejected_batches']})"),
        ("ingest (reports/s over the run)", out["ingest_reports_per_s"]),
        ("batch post p50 / p95 (ms)", f"{out['post_p50_ms']} / {out['post_p95_ms']}"),
        ("post late behind the clock p95 / max (s)", f"{out['lag_p95_s']} / {out['lag_max_s']}"),
        ("wall time (s)", out["wall_s"]),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    for r in out["false_alarm_reasons"]:
        print(f"false alarm: {r}", file=sys.stderr)
    for e in out["errors"]:
        print(f"error: {e}", file=sys.stderr)


def _share(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _triple(out: dict[str, Any], key: str) -> str:
    return " / ".join(str(out[f"{key}_{q}_s"]) for q in ("p50", "p95", "max"))
