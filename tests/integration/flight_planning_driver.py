"""A small stand-in for uss_qualifier: drives the service over HTTP with ``uas-standards`` types only.

* :class:`Driver` is the test driver of the flight_planning v1 interface (virtual user + test director);
* :class:`ControlUss` plays the qualifier's control USS: its flights reach us the way a peer's would
  without a DSS, as F3548 notifications (``POST /uss/v1/operational_intents``);
* :meth:`Driver.shared` does the "validate sharing" step against our DSS-shaped query and the F3548
  details endpoint.

Every response body is validated against the shared YAML (tests/spec_validation.py) and parsed with the
``uas-standards`` type; a schema error fails the call at once.
"""

from __future__ import annotations

import json
import time
import uuid
from datetime import UTC, datetime
from typing import Any

import httpx
from implicitdict import ImplicitDict, StringBasedDateTime
from pyproj import Geod
from uas_standards.astm.f3548.v21 import api as f3548
from uas_standards.interuss.automated_testing.flight_planning.v1 import api as fp

from tests.spec_validation import f3548_errors, flight_planning_errors

GEOD = Geod(ellps="WGS84")
#: Far from the DC scenario's NFZs (the service plans anywhere; the airspace only adds obstacles).
BASE_LON, BASE_LAT = -97.0, 38.0


def _json(obj: Any) -> Any:
    return json.loads(json.dumps(obj))


def _point(east_m: float, north_m: float, base: tuple[float, float] | None = None) -> tuple[float, float]:
    lon0, lat0 = base or (BASE_LON, BASE_LAT)
    lon, lat, _ = GEOD.fwd(lon0, lat0, 90.0, east_m) if east_m else (lon0, lat0, 0)
    lon, lat, _ = GEOD.fwd(lon, lat, 0.0, north_m) if north_m else (lon, lat, 0)
    return float(lon), float(lat)


def _rfc3339(t: float) -> StringBasedDateTime:
    return StringBasedDateTime(datetime.fromtimestamp(t, UTC))


def fp_volume(
    x0: float,
    x1: float,
    t0: float,
    t1: float,
    lo: float = 50.0,
    hi: float = 120.0,
    base: tuple[float, float] | None = None,
) -> fp.Volume4D:
    """An interface Volume4D: a box from ``x0`` to ``x1`` metres east of ``base``, 200 m north-south."""
    corners = [_point(x, y, base) for x, y in ((x0, 0.0), (x1, 0.0), (x1, 200.0), (x0, 200.0))]
    return fp.Volume4D(
        volume=fp.Volume3D(
            outline_polygon=fp.Polygon(vertices=[fp.LatLngPoint(lng=a, lat=b) for a, b in corners]),
            altitude_lower=fp.Altitude(
                value=lo, reference=fp.AltitudeReference.W84, units=fp.AltitudeUnits.M
            ),
            altitude_upper=fp.Altitude(
                value=hi, reference=fp.AltitudeReference.W84, units=fp.AltitudeUnits.M
            ),
        ),
        time_start=fp.Time(value=_rfc3339(t0), format=fp.TimeFormat.RFC3339),
        time_end=fp.Time(value=_rfc3339(t1), format=fp.TimeFormat.RFC3339),
    )


def f3548_volume(
    x0: float,
    x1: float,
    t0: float,
    t1: float,
    lo: float = 50.0,
    hi: float = 120.0,
    base: tuple[float, float] | None = None,
) -> f3548.Volume4D:
    corners = [_point(x, y, base) for x, y in ((x0, 0.0), (x1, 0.0), (x1, 200.0), (x0, 200.0))]
    w84 = f3548.AltitudeReference.W84
    return f3548.Volume4D(
        volume=f3548.Volume3D(
            outline_polygon=f3548.Polygon(vertices=[f3548.LatLngPoint(lng=a, lat=b) for a, b in corners]),
            altitude_lower=f3548.Altitude(value=lo, reference=w84, units=f3548.AltitudeUnits.M),
            altitude_upper=f3548.Altitude(value=hi, reference=w84, units=f3548.AltitudeUnits.M),
        ),
        time_start=f3548.Time(value=_rfc3339(t0), format=f3548.TimeFormat.RFC3339),
        time_end=f3548.Time(value=_rfc3339(t1), format=f3548.TimeFormat.RFC3339),
    )


def flight_plan(
    volumes: list[fp.Volume4D], usage: str = "Planned", uas: str = "Nominal", priority: int = 0
) -> fp.FlightPlan:
    return fp.FlightPlan(
        basic_information=fp.BasicFlightPlanInformation(
            usage_state=fp.BasicFlightPlanInformationUsageState(usage),
            uas_state=fp.FunctionalState(uas),
            area=volumes,
        ),
        astm_f3548_21=fp.ASTMF354821OpIntentInformation(priority=priority),
    )


class SchemaError(AssertionError):
    pass


def _check(errors: list[str]) -> None:
    if errors:
        raise SchemaError("; ".join(errors))


class Driver:
    """The flight_planning client (tokens with both interface scopes and utm.strategic_coordination)."""

    def __init__(self, base: str, token: str) -> None:
        self.http = httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=60)
        self.calls = 0

    def close(self) -> None:
        self.http.close()

    def status(self) -> fp.StatusResponse:
        r = self.http.get("/flight_planning/v1/status")
        assert r.status_code == 200, r.text
        return self._parsed("StatusResponse", r.json(), fp.StatusResponse)

    def upsert(
        self, plan_id: str, plan: fp.FlightPlan, style: str = "IfAllowed"
    ) -> fp.UpsertFlightPlanResponse:
        req = fp.UpsertFlightPlanRequest(
            flight_plan=plan, execution_style=fp.ExecutionStyle(style), request_id=str(uuid.uuid4())
        )
        r = self.http.put(f"/flight_planning/v1/flight_plans/{plan_id}", json=_json(req))
        assert r.status_code == 200, r.text  # a conflict is planning_result Rejected, never a 4xx
        return self._parsed("UpsertFlightPlanResponse", r.json(), fp.UpsertFlightPlanResponse)

    def upsert_raw(self, plan_id: str, body: dict[str, Any]) -> httpx.Response:
        return self.http.put(f"/flight_planning/v1/flight_plans/{plan_id}", json=body)

    def delete(self, plan_id: str) -> fp.DeleteFlightPlanResponse:
        r = self.http.delete(f"/flight_planning/v1/flight_plans/{plan_id}")
        assert r.status_code == 200, r.text
        return self._parsed("DeleteFlightPlanResponse", r.json(), fp.DeleteFlightPlanResponse)

    def clear_area(self, extent: fp.Volume4D) -> fp.ClearAreaResponse:
        req = fp.ClearAreaRequest(request_id=str(uuid.uuid4()), extent=extent)
        r = self.http.post("/flight_planning/v1/clear_area_requests", json=_json(req))
        assert r.status_code == 200, r.text
        return self._parsed("ClearAreaResponse", r.json(), fp.ClearAreaResponse)

    def notifications(self, after: float) -> fp.QueryUserNotificationsResponse:
        r = self.http.get("/flight_planning/v1/user_notifications", params={"after": str(_rfc3339(after))})
        assert r.status_code == 200, r.text
        return self._parsed("QueryUserNotificationsResponse", r.json(), fp.QueryUserNotificationsResponse)

    def _parsed(self, schema: str, body: Any, cls: type) -> Any:
        self.calls += 1
        _check(flight_planning_errors(schema, body))
        return ImplicitDict.parse(body, cls)

    # ---------------------------------------------------------------- "validate sharing" without a DSS

    def shared(self, extent: f3548.Volume4D) -> list[f3548.OperationalIntent]:
        """Our operational intents meeting ``extent``: references from the DSS-shaped query, then details."""
        q = f3548.QueryOperationalIntentReferenceParameters(area_of_interest=extent)
        r = self.http.post("/dss/v1/operational_intent_references/query", json=_json(q))
        assert r.status_code == 200, r.text
        self.calls += 1
        _check(f3548_errors("QueryOperationalIntentReferenceResponse", r.json()))
        refs = ImplicitDict.parse(r.json(), f3548.QueryOperationalIntentReferenceResponse)
        out = []
        for ref in refs.operational_intent_references:
            d = self.http.get(f"/uss/v1/operational_intents/{ref.id}")
            assert d.status_code == 200, d.text
            self.calls += 1
            _check(f3548_errors("GetOperationalIntentDetailsResponse", d.json()))
            out.append(
                ImplicitDict.parse(d.json(), f3548.GetOperationalIntentDetailsResponse).operational_intent
            )
        return out


class ControlUss:
    """The qualifier's control USS: its flights notified to us as F3548 operational intents."""

    def __init__(self, base: str, token: str, name: str = "control_uss") -> None:
        self.http = httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=60)
        self.name = name
        self.versions: dict[str, int] = {}

    def close(self) -> None:
        self.http.close()

    def put(
        self,
        intent_id: str,
        volumes: list[f3548.Volume4D],
        priority: int,
        state: str = "Accepted",
        off_nominal: list[f3548.Volume4D] | None = None,
    ) -> None:
        version = self.versions.get(intent_id, 0) + 1
        self.versions[intent_id] = version
        everything = volumes + (off_nominal or [])
        t0 = min(v.time_start.value.datetime for v in everything)
        t1 = max(v.time_end.value.datetime for v in everything)
        ref = f3548.OperationalIntentReference(
            id=intent_id,
            manager=self.name,
            uss_availability=f3548.UssAvailabilityState.Normal,
            version=version,
            state=f3548.OperationalIntentState(state),
            ovn=f"ovn-{intent_id[:8]}-{version}",
            time_start=f3548.Time(value=StringBasedDateTime(t0), format=f3548.TimeFormat.RFC3339),
            time_end=f3548.Time(value=StringBasedDateTime(t1), format=f3548.TimeFormat.RFC3339),
            uss_base_url="https://control-uss.example.com",
            subscription_id=str(uuid.uuid4()),
        )
        body = f3548.PutOperationalIntentDetailsParameters(
            operational_intent_id=intent_id,
            operational_intent=f3548.OperationalIntent(
                reference=ref,
                details=f3548.OperationalIntentDetails(
                    volumes=volumes, off_nominal_volumes=off_nominal or [], priority=priority
                ),
            ),
            subscriptions=[
                f3548.SubscriptionState(subscription_id=str(uuid.uuid4()), notification_index=version)
            ],
        )
        r = self.http.post("/uss/v1/operational_intents", json=_json(body))
        assert r.status_code == 204, r.text

    def remove(self, intent_id: str) -> None:
        body = f3548.PutOperationalIntentDetailsParameters(
            operational_intent_id=intent_id,
            subscriptions=[f3548.SubscriptionState(subscription_id=str(uuid.uuid4()), notification_index=99)],
        )
        r = self.http.post("/uss/v1/operational_intents", json=_json(body))
        assert r.status_code == 204, r.text


def now() -> float:
    return time.time()
