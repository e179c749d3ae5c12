"""Drive a running service with InterUSS's own client, unmodified: their ``V1FlightPlannerClient``
through their ``UTMClientSession``, and their F3548 ``DSSInstance`` client for our USS endpoints.

Run with the interop venv's Python (``scripts/interop_venv.sh`` prints it)::

    $VENV_PY tests/interop/driver.py --base-url http://127.0.0.1:8000 --table

The flights are their standard conflicting flights (:mod:`intents`) on the DC scenario; the steps follow
the uss_qualifier scenario documents (``../shared/interfaces/uss_qualifier/``): PrepareFlightPlanners,
ConflictEqualPriorityNotPermitted (SCD0035), ConflictHigherPriority (SCD0015, the SCD0090 user
notification), FlightIntentValidation's cancellation and the cleanup's "Successful flight deletion"
(200, or 404 for an unknown flight). Every request and response body goes through their schema
validation against the shared YAMLs; our notifications reach a receiver that checks them as their
mock_uss does. Prints one JSON document (``--table``: also a table of step, expected, actual); exits 1
when a step fails, 0 otherwise. Needs the service's worker running for the notifications.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

from control_uss import ControlUss
from intents import DC_REFERENCE, INTENTS, resolve
from monitoring.monitorlib import fetch
from monitoring.monitorlib.clients.flight_planning.client import PlanningActivityError
from monitoring.monitorlib.clients.flight_planning.client_v1 import V1FlightPlannerClient
from monitoring.monitorlib.clients.flight_planning.flight_info import ExecutionStyle, extents_of
from monitoring.monitorlib.clients.flight_planning.planning import PlanningActivityResponse
from monitoring.monitorlib.fetch import Query, QueryError
from monitoring.monitorlib.geotemporal import Volume4D
from monitoring.monitorlib.infrastructure import UTMClientSession
from monitoring.uss_qualifier.resources.astm.f3548.v21.dss import DSSInstance
from support import DevTokenAdapter, NotificationReceiver, SchemaChecker
from uas_standards.astm.f3548.v21 import api as f3548
from uas_standards.astm.f3548.v21.constants import Scope as F3548Scope

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
PARTICIPANT = "uam-deconfliction"
FLIGHT_PLANNING_PREFIX = "/flight_planning/v1"


def _v(x: Any) -> str:
    """An enum member's value (their enums print as ``Class.member``), anything else as a string."""
    return str(getattr(x, "value", x))


def _said(q: Query) -> str:
    """The status code, and for an error the problem's detail (or their ``message``)."""
    body = q.response.json or {}
    why = body.get("detail") or body.get("message") if q.status_code >= 400 else None
    return f"{q.status_code}" + (f": {str(why)[:70]}" if why else "")


class Run:
    """One pass of the steps against ``args.base_url``; results in :attr:`steps`."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.ref = (args.lng, args.lat)
        interfaces = Path(args.interfaces).resolve()
        self.utm_yaml = interfaces / "astm-f3548" / "utm.yaml"
        self.checker = SchemaChecker(interfaces)
        self.adapter = DevTokenAdapter(Path(args.key_dir), args.subject, args.audience, args.issuer)
        self.session = UTMClientSession(args.base_url, self.adapter, timeout_seconds=args.timeout)
        # the planner's base URL ends with the interface's prefix, as in a uss_qualifier configuration
        planner = UTMClientSession(args.base_url + FLIGHT_PLANNING_PREFIX, self.adapter, args.timeout)
        self.client = V1FlightPlannerClient(planner, PARTICIPANT)
        self.dss = DSSInstance(
            PARTICIPANT,
            [],
            args.base_url,
            self.session,
            [F3548Scope.StrategicCoordination, F3548Scope.ConformanceMonitoringForSituationalAwareness],
        )
        peer = DevTokenAdapter(Path(args.key_dir), "control_uss", args.audience, args.issuer)
        self.control = ControlUss(args.base_url, peer, args.timeout, "control_uss")
        self.steps: list[dict[str, Any]] = []
        self.t0 = time.monotonic()
        self.parse_errors: list[str] = []
        self.receiver = NotificationReceiver(
            (Path(args.key_dir) / "dev-public.pem").read_text(),
            args.peer_audience,
            self.checker,
            self.utm_yaml,
        )

    # ---------------------------------------------------------------- bookkeeping

    def record(self, step: str, expected: str, actual: str, ok: bool) -> bool:
        at = round(time.monotonic() - self.t0, 1)
        self.steps.append({"step": step, "expected": expected, "actual": actual, "ok": bool(ok), "t_s": at})
        return bool(ok)

    def checked(self, queries: list[Query]) -> None:
        for q in queries:
            self.checker.query(q)

    def failed(self, what: str, exc: Exception) -> str:
        queries = getattr(exc, "queries", []) or []
        self.checked(queries)
        if "parse" in str(exc).lower():
            self.parse_errors.append(f"{what}: {exc}")
        codes = ",".join(str(q.status_code) for q in queries)
        return f"{type(exc).__name__} (HTTP {codes}): {str(exc)[:200]}"

    # ---------------------------------------------------------------- their client's calls

    def plan(
        self, intent: str, style: ExecutionStyle = ExecutionStyle.IfAllowed, flight_id: str | None = None
    ) -> PlanningActivityResponse | str:
        info = resolve(intent, self.ref)
        try:
            if flight_id is None:
                resp = self.client.try_plan_flight(info, style, flight_id=str(uuid.uuid4()))
            else:
                resp = self.client.try_update_flight(flight_id, info, style)
        except PlanningActivityError as exc:
            return self.failed(intent, exc)
        self.checked(resp.queries)
        return resp

    def end(self, flight_id: str) -> PlanningActivityResponse | str:
        try:
            resp = self.client.try_end_flight(flight_id, ExecutionStyle.IfAllowed)
        except PlanningActivityError as exc:
            return self.failed("end", exc)
        self.checked(resp.queries)
        return resp

    def planning_step(
        self, step: str, resp: PlanningActivityResponse | str, result: str, status: str, cites: str = ""
    ) -> bool:
        expected = f"{result}, {status}" + (f", cites {cites}" if cites else "")
        if isinstance(resp, str):
            return self.record(step, expected, resp, False)
        notes = resp.notes or ""
        actual = f"{_v(resp.activity_result)}, {_v(resp.flight_plan_status)}"
        if cites:
            actual += f", cites {cites}" if cites in notes else f", notes: {notes[:80] or '-'}"
        ok = resp.activity_result == result and resp.flight_plan_status == status and cites in notes
        return self.record(step, expected, actual, ok)

    def extent(self) -> Any:
        """The 4D box of every flight (their ``extents_of``), with a minute of margin either side."""
        box = extents_of([resolve(name, self.ref) for name in INTENTS])
        minute = datetime.timedelta(minutes=1)
        return Volume4D(
            volume=box.volume, time_start=box.time_start.offset(-minute), time_end=box.time_end.offset(minute)
        )

    def shared(self) -> list[f3548.OperationalIntent] | str:
        """Our intents in the area: their DSS query, then their getOperationalIntentDetails of each."""
        try:
            refs, q = self.dss.find_op_intent(self.extent().to_f3548v21())
            self.checked([q])
            out = []
            for ref in refs:
                oi, q = self.dss.get_full_op_intent(ref, PARTICIPANT)
                self.checked([q])
                out.append(oi)
            return out
        except QueryError as exc:
            return self.failed("shared", exc)

    def our_call(self, verb: str, path: str, scope: str, body: dict[str, Any] | None = None) -> Query:
        """A call to one of our own endpoints through their session (their query record)."""
        kwargs: dict[str, Any] = {"scope": scope}
        if body is not None:
            kwargs["json"] = body
        q = fetch.query_and_describe(self.session, verb, path, participant_id=PARTICIPANT, **kwargs)
        self.checked([q])
        return q

    # ---------------------------------------------------------------- the steps

    def run(self) -> None:
        c = self.client
        try:
            ready = c.report_readiness()
            self.checked(ready.queries)
            self.record(
                "report_readiness",
                "Ready (no errors)",
                "; ".join(ready.errors or []) or "Ready",
                not ready.errors,
            )
        except PlanningActivityError as exc:
            self.record("report_readiness", "Ready (no errors)", self.failed("readiness", exc), False)
            return
        self.clear_area("clear_area (PrepareFlightPlanners)")
        sub_id = self.subscribe()

        flight1 = self.plan("flight1_planned")
        self.planning_step("plan flight 1 (priority 0)", flight1, "Completed", "Planned")
        f1 = flight1.flight_id if not isinstance(flight1, str) else str(uuid.uuid4())
        self.planning_step(
            "activate flight 1", self.plan("flight1_activated", flight_id=f1), "Completed", "OkToFly"
        )
        mine = self.shared()
        f1_intent = self.sharing_step("flight 1 shared (F3548 details)", mine, {0: "Activated"})

        self.planning_step(
            "plan flight 2 over flight 1, equal priority",
            self.plan("equal_prio_flight2_planned"),
            "Rejected",
            "NotPlanned",
            "SCD0035",
        )
        since = datetime.datetime.now(datetime.UTC) - datetime.timedelta(seconds=1)
        flight2 = self.plan("flight2_planned")
        self.planning_step("plan flight 2 over flight 1, priority 100", flight2, "Completed", "Planned")
        f2 = flight2.flight_id if not isinstance(flight2, str) else str(uuid.uuid4())
        self.notifications_step("get_user_notifications (flight 2 planned in conflict)", since)

        self.planning_step("end flight 1 (DELETE)", self.end(f1), "Completed", "Closed")
        self.planning_step(
            "Hypothetical plan of flight 1 under flight 2",
            self.plan("flight1_planned", ExecutionStyle.Hypothetical),
            "Rejected",
            "NotPlanned",
            "SCD0015",
        )
        f2_intent = self.sharing_step("only flight 2 shared", self.shared(), {100: "Accepted"})
        self.control_uss_steps()

        self.planning_step(
            "activate flight 2", self.plan("flight2_activated", flight_id=f2), "Completed", "OkToFly"
        )
        self.telemetry_step("telemetry GET of flight 2, activated (nominal)", f2_intent, 409)
        self.planning_step(
            "flight 2 off-nominal",
            self.plan("flight2_nonconforming", flight_id=f2),
            "Completed",
            "OffNominal",
        )
        self.telemetry_step("telemetry GET of flight 2, nonconforming, no report yet", f2_intent, 412)

        self.planning_step("end flight 2 (DELETE)", self.end(f2), "Completed", "Closed")
        self.unknown_flight_step()
        self.clear_area("clear_area (cleanup)")
        left = self.shared()
        self.record(
            "area is clear (DSS query)",
            "no intents",
            left if isinstance(left, str) else f"{len(left)} intent(s)",
            left == [],
        )
        self.notification_steps([i for i in (f1_intent, f2_intent) if i is not None], sub_id)

    def unknown_flight_step(self) -> None:
        """Their try_end_flight of a flight we never had: a PlanningActivityError on our 404, which
        their cleanup ("Successful flight deletion") accepts."""
        try:
            resp = self.client.try_end_flight(str(uuid.uuid4()), ExecutionStyle.IfAllowed)
            self.checked(resp.queries)
            self.record("DELETE an unknown flight", "404", f"200 {_v(resp.activity_result)}", False)
        except PlanningActivityError as exc:
            queries = exc.queries or []
            self.checked(queries)
            code = queries[-1].status_code if queries else None
            self.record("DELETE an unknown flight", "404", str(code), code == 404)

    def clear_area(self, step: str) -> None:
        try:
            resp = self.client.clear_area(self.extent())
            self.checked(resp.queries)
            self.record(step, "success", "; ".join(resp.errors or []) or "success", not resp.errors)
        except PlanningActivityError as exc:
            self.record(step, "success", self.failed("clear_area", exc), False)

    def subscribe(self) -> str:
        """A subscription of the receiver to our intents in the area (our ``PUT /subscriptions/{id}``)."""
        sub_id = str(uuid.uuid4())
        body = f3548.PutSubscriptionParameters(
            extents=self.extent().to_f3548v21(),
            uss_base_url=self.receiver.base_url,
            notify_for_operational_intents=True,
            notify_for_constraints=False,
        )
        q = self.our_call(
            "PUT", f"/subscriptions/{sub_id}", F3548Scope.StrategicCoordination, json.loads(json.dumps(body))
        )
        if q.response.json is not None:
            self.checker.schema(
                self.utm_yaml, "PutSubscriptionResponse", q.response.json, "PUT /subscriptions"
            )
        self.record("subscribe the receiver (PUT /subscriptions)", "200", _said(q), q.status_code == 200)
        return sub_id

    def sharing_step(
        self, step: str, shared: list[f3548.OperationalIntent] | str, want: dict[int, str]
    ) -> f3548.OperationalIntent | None:
        expected = ", ".join(f"priority {p} {s}" for p, s in want.items())
        if isinstance(shared, str):
            self.record(step, expected, shared, False)
            return None
        got = {oi.details.priority: _v(oi.reference.state) for oi in shared}
        actual = ", ".join(f"priority {p} {s}" for p, s in sorted(got.items())) or "none"
        self.record(step, expected, actual, got == want)
        return next((oi for oi in shared if oi.details.priority in want), None)

    def notifications_step(self, step: str, since: datetime.datetime) -> None:
        got, q = self.client.get_user_notifications(since)
        self.checked([q])
        if got is None:
            self.parse_errors.append(f"user notifications (HTTP {q.status_code}) not parsed")
            self.record(
                "get_user_notifications", ">= 1 notification", f"not parsed (HTTP {q.status_code})", False
            )
            return
        kinds = sorted({_v(n.conflicts) for n in got.user_notifications})
        self.record(
            step,
            ">= 1 notification (conflicts Single)",
            f"{len(got.user_notifications)} ({', '.join(kinds) or '-'})",
            len(got.user_notifications) >= 1 and "Single" in kinds,
        )

    def control_uss_steps(self) -> None:
        """A control USS's intent (flight 1's shape, priority 0) notified over flight 2 with their F3548
        client: 204 and our user told (SCD0095); then its removal, 204."""
        intent_id = str(uuid.uuid4())
        since = datetime.datetime.now(datetime.UTC) - datetime.timedelta(seconds=1)
        volumes = resolve("flight1_planned", self.ref).basic_information.area.to_f3548v21()
        if self.peer_step(
            "control USS notifies its intent over flight 2 (their F3548 client)",
            lambda: self.control.notify(intent_id, volumes, 0),
        ):
            self.notifications_step(
                "get_user_notifications (SCD0095: the peer's intent meets flight 2)", since
            )
        self.peer_step("control USS notifies its removal", lambda: self.control.remove(intent_id))

    def peer_step(self, step: str, call: Callable[[], Query]) -> bool:
        try:
            q = call()
        except QueryError as exc:
            return self.record(step, "204", self.failed("notify", exc), False)
        self.checked([q])
        return self.record(step, "204", _said(q), q.status_code == 204)

    def telemetry_step(self, step: str, intent: f3548.OperationalIntent | None, code: int) -> None:
        """Their getOperationalIntentTelemetry: 412 gives None (no data yet), any other error QueryError."""
        expected = f"{code}" + (" (None)" if code == 412 else " (their QueryError)")
        if intent is None:
            self.record(step, expected, "no shared intent to ask about", False)
            return
        try:
            tel, q = self.dss.get_op_intent_telemetry(intent.reference, PARTICIPANT)
            self.checked([q])
            self.record(
                step, expected, _said(q) + ("" if tel is None else " (telemetry)"), q.status_code == code
            )
        except QueryError as exc:
            queries = exc.queries or []
            self.checked(queries)
            got = queries[-1].status_code if queries else None
            self.record(
                step, expected, (_said(queries[-1]) if queries else str(exc)[:120]), got == code != 412
            )

    def notification_steps(self, intents: list[f3548.OperationalIntent], sub_id: str) -> None:
        """Our notifications at the receiver: each intent's, ending with its removal, all valid."""
        deadline = time.monotonic() + self.args.notification_wait
        ids = [oi.reference.id for oi in intents]

        def removed(i: str) -> bool:
            got = self.receiver.about(i)
            return bool(got) and "operational_intent" not in got[-1].body

        while time.monotonic() < deadline and not all(removed(i) for i in ids):
            time.sleep(0.5)
        for n, i in enumerate(ids, start=1):
            got = self.receiver.about(i)
            states = [
                _v(x.parsed.operational_intent.reference.state)
                if x.parsed and x.parsed.get("operational_intent")
                else "removed"
                for x in got
            ]
            bad = [p for x in got for p in x.problems]
            self.record(
                f"notifications of intent {n} (their token check, type, utm.yaml)",
                "valid, last one the removal",
                (", ".join(states) or "none") + (f"; {bad[0]}" if bad else ""),
                bool(got) and removed(i) and not bad,
            )
        self.record(
            "notification tokens refused by their validator",
            "0",
            str(len(self.receiver.refused)),
            not self.receiver.refused,
        )
        q = self.our_call("DELETE", f"/subscriptions/{sub_id}", F3548Scope.StrategicCoordination)
        self.record("unsubscribe (DELETE /subscriptions)", "200", _said(q), q.status_code == 200)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    key_dir = os.environ.get("AUTH_DEV_KEY_DIR") or str(
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "uam-deconfliction"
    )
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--base-url", default="http://127.0.0.1:8000", help="the service (AUTH_MODE=dev)")
    p.add_argument("--subject", default="uss_qualifier", help="the test driver's token subject")
    p.add_argument("--key-dir", default=key_dir, help="the service's dev key pair (AUTH_DEV_KEY_DIR)")
    p.add_argument("--audience", default=os.environ.get("AUTH_AUDIENCE") or "uam-deconfliction")
    p.add_argument("--issuer", default=os.environ.get("AUTH_ISSUER"), help="AUTH_ISSUER, when set")
    p.add_argument(
        "--interfaces", default=str(REPO / ".." / "shared" / "interfaces"), help="the shared YAMLs"
    )
    p.add_argument(
        "--peer-audience",
        default=os.environ.get("USS_PEER_AUDIENCE") or os.environ.get("AUTH_AUDIENCE") or "uam-deconfliction",
    )
    p.add_argument("--lng", type=float, default=DC_REFERENCE[0], help="where the flights go (degrees)")
    p.add_argument("--lat", type=float, default=DC_REFERENCE[1])
    p.add_argument("--timeout", type=float, default=60.0, help="their client's read timeout, seconds")
    p.add_argument("--notification-wait", type=float, default=45.0, help="seconds to wait for notifications")
    p.add_argument("--table", action="store_true", help="also print a table of step, expected, actual")
    return p.parse_args(argv)


def table(steps: list[dict[str, Any]]) -> str:
    w = [max(len(s[k]) for s in steps) for k in ("step", "expected", "actual")]
    rows = [
        f"| {'step':<{w[0]}} | {'expected':<{w[1]}} | {'actual':<{w[2]}} | ok |",
        f"|{'-' * (w[0] + 2)}|{'-' * (w[1] + 2)}|{'-' * (w[2] + 2)}|-----|",
    ]
    for s in steps:
        ok = "yes" if s["ok"] else "NO"
        rows.append(f"| {s['step']:<{w[0]}} | {s['expected']:<{w[1]}} | {s['actual']:<{w[2]}} | {ok:<3} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    # uss_qualifier's own knobs for its queries: a shared 2-core machine can be slower than its defaults
    fetch.settings.read_timeout_seconds = args.timeout
    t0 = time.monotonic()
    run = Run(args)
    try:
        run.run()
    finally:
        run.receiver.close()
    out = {
        "steps": run.steps,
        "parse_errors": run.parse_errors,
        "schema": {
            "validated": run.checker.validated,
            "errors": run.checker.errors,
            "not_in_yamls": sorted(set(run.checker.not_in_yamls)),
        },
        "tokens_minted": [" ".join(s) for s in run.adapter.minted],
        "elapsed_s": round(time.monotonic() - t0, 1),
    }
    if args.table:
        print(table(run.steps))
        print(
            f"\n{sum(s['ok'] for s in run.steps)} of {len(run.steps)} steps as expected; "
            f"{len(run.parse_errors)} parse errors; {len(run.checker.errors)} schema errors in "
            f"{run.checker.validated} bodies; {out['elapsed_s']} s"
        )
        for e in run.parse_errors + run.checker.errors:
            print("  " + e)
    else:
        print(json.dumps(out, indent=1))
    ok = all(s["ok"] for s in run.steps) and not run.parse_errors and not run.checker.errors
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
