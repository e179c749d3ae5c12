"""Pydantic mirrors of the InterUSS flight_planning v1 types (``flight_planning.yaml`` 0.7.0 and the
files beside it), field names exactly as the interface's. ``uas_standards``'s
``interuss.automated_testing.flight_planning.v1.api`` holds the reference types; the tests build their
requests with those and validate our answers against the YAML itself.

Requests are accepted a little more strictly than the YAML where the YAML leaves a body meaningless:
a circle needs its centre and radius, a polygon 3 to 10,000 vertices. Unknown fields are ignored, as the
interface asks. The parts of a flight plan the service does not use (``uas``, ``operator``,
``telemetry``, jurisdiction extensions) are kept as given and echoed in ``as_planned``.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.api.f3548_models import RFC3339, wire_enum
from app.settings import F3548_MAX_VERTICES

API_NAME = "Flight Planning Automated Testing Interface"
API_VERSION = "v0.7.0"
#: The interface's FlightPlanID pattern writes the variant nibble as ``[8-b]``, an ASCII range that also
#: admits ``:;<=>?@A-Z[\]^_`` and backtick; we take the intended RFC 4122 variant (8, 9, a, b).
FLIGHT_PLAN_ID = r"^[0-9a-fA-F]{8}-[0-9a-fA-F]{4}-4[0-9a-fA-F]{3}-[89abAB][0-9a-fA-F]{3}-[0-9a-fA-F]{12}$"


class _Model(BaseModel):
    model_config = ConfigDict(extra="ignore")


# -------------------------------------------------------------------- geotemporal.yaml


class Time(_Model):
    value: str = Field(pattern=RFC3339, max_length=40, description="RFC 3339; the time zone must be 'Z'")
    format: Literal["RFC3339"]


class Altitude(_Model):
    value: float = Field(ge=-8000, le=100000, allow_inf_nan=False)
    reference: Literal["W84", "SFC", "Takeoff"] = Field(description="only W84 is supported for planning")
    units: Literal["M"]


class LatLngPoint(_Model):
    lng: float = Field(ge=-180, le=180, allow_inf_nan=False)
    lat: float = Field(ge=-90, le=90, allow_inf_nan=False)


class Polygon(_Model):
    vertices: list[LatLngPoint] = Field(min_length=3, max_length=F3548_MAX_VERTICES)


class Radius(_Model):
    value: float = Field(gt=0, le=1_000_000, allow_inf_nan=False, description="metres")
    units: Literal["M"]


class Circle(_Model):
    center: LatLngPoint
    radius: Radius


class Volume3D(_Model):
    outline_circle: Circle | None = None
    outline_polygon: Polygon | None = None
    altitude_lower: Altitude | None = None
    altitude_upper: Altitude | None = None


class Volume4D(_Model):
    volume: Volume3D
    time_start: Time | None = None
    time_end: Time | None = None


# -------------------------------------------------------------------- flight_planning.yaml


UsageState = wire_enum("UsageState", "Planned InUse Closed")
UasState = wire_enum(
    "UasState", "Nominal OffNominal Contingent NotSpecified", "telemetry.yaml ``FunctionalState``."
)
ExecutionStyle = wire_enum("ExecutionStyle", "Hypothetical IfAllowed InReality")
PlanningActivityResult = wire_enum("PlanningActivityResult", "Completed Rejected Failed NotSupported")
FlightPlanStatus = wire_enum("FlightPlanStatus", "NotPlanned Planned OkToFly OffNominal Closed")
AdvisoryInclusion = wire_enum(
    "AdvisoryInclusion", "Unknown AtLeastOneAdvisoryOrCondition NoAdvisoriesOrConditions"
)


class BasicFlightPlanInformation(_Model):
    usage_state: UsageState
    uas_state: UasState | None = None
    area: list[Volume4D] = Field(default_factory=list, max_length=1000)
    description: str | None = Field(None, max_length=10_000)
    utm_id: str | None = Field(None, max_length=1000)
    specific_session_id: str | None = Field(None, max_length=1000)


class ASTMF354821OpIntentInformation(_Model):
    priority: int | None = Field(0, ge=-(2**31), le=2**31 - 1)


class FlightPlan(_Model):
    basic_information: BasicFlightPlanInformation
    uas: dict[str, Any] | None = None
    operator: dict[str, Any] | None = None
    telemetry: dict[str, Any] | None = None
    astm_f3548_21: ASTMF354821OpIntentInformation | None = None
    uspace_flight_authorisation: dict[str, Any] | None = None
    rpas_operating_rules_2_6: dict[str, Any] | None = None
    additional_information: dict[str, Any] | None = None


class UpsertFlightPlanRequest(_Model):
    flight_plan: FlightPlan
    execution_style: ExecutionStyle
    request_id: str = Field(min_length=1, max_length=200)


class UpsertFlightPlanResponse(_Model):
    planning_result: PlanningActivityResult
    notes: str | None = None
    flight_plan_status: FlightPlanStatus
    as_planned: FlightPlan | None = None
    includes_advisories: AdvisoryInclusion | None = None


class DeleteFlightPlanResponse(_Model):
    planning_result: PlanningActivityResult
    notes: str | None = None
    flight_plan_status: FlightPlanStatus
    includes_advisories: AdvisoryInclusion | None = None


class ClearAreaRequest(_Model):
    request_id: str = Field(min_length=1, max_length=200)
    extent: Volume4D


class ClearAreaOutcome(_Model):
    success: bool = False
    message: str | None = None
    details: dict[str, Any] | None = None


class ClearAreaResponse(_Model):
    outcome: ClearAreaOutcome


class StatusResponse(_Model):
    status: Literal["Starting", "Ready"]
    api_name: str | None = None
    api_version: str | None = None


class UserNotification(_Model):
    observed_at: Time
    message: str | None = None
    conflicts: Literal["Unknown", "None", "Single", "Multiple"] | None = None


class QueryUserNotificationsResponse(_Model):
    user_notifications: list[UserNotification]
