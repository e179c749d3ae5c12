"""Pydantic mirrors of the ASTM F3548-21 OpenAPI types we serve and accept (field names exactly as the
standard's; the ``uas_standards`` package holds the reference types, and tests parse our responses
with them). Input limits (app.api.limits) are built in: vertices 3..10,000 with valid lon/lat and a
simple polygon, altitudes W84 metres in range with lower < upper, RFC 3339 times with end > start.
"""

from __future__ import annotations

import re
import sys
from datetime import datetime
from enum import StrEnum
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from app.api.limits import F3548_MAX_VERTICES, AltitudeM, Latitude, LimitError, Longitude, check_polygon
from app.settings import MAX_INTENT_VOLUMES

RFC3339 = r"^\d{4}-\d{2}-\d{2}[Tt]\d{2}:\d{2}:\d{2}(\.\d{1,9})?([Zz]|[+-]\d{2}:\d{2})$"


def _real_time(value: str) -> str:
    text = value[:-1] + "+00:00" if value[-1:] in "Zz" else value
    try:
        datetime.fromisoformat(re.sub(r"(\.\d{6})\d+", r"\1", text))
    except ValueError:
        raise LimitError(f"{value!r} is not a valid RFC 3339 time") from None
    return value


def _posix(value: str) -> float:
    text = value[:-1] + "+00:00" if value[-1:] in "Zz" else value
    return datetime.fromisoformat(re.sub(r"(\.\d{6})\d+", r"\1", text)).timestamp()


class _Model(BaseModel):
    model_config = ConfigDict(extra="ignore")


class Time(_Model):
    value: Annotated[str, Field(pattern=RFC3339, max_length=40), AfterValidator(_real_time)] = Field(
        description="RFC 3339 time; we answer in UTC with 'Z'"
    )
    format: Literal["RFC3339"] = "RFC3339"

    @property
    def posix(self) -> float:
        return _posix(self.value)


class Altitude(_Model):
    value: AltitudeM
    reference: Literal["W84"] = "W84"
    units: Literal["M"] = "M"


class LatLngPoint(_Model):
    lng: Longitude
    lat: Latitude


class Radius(_Model):
    value: float = Field(gt=0, le=1_000_000, allow_inf_nan=False, description="metres")
    units: Literal["M"] = "M"


class Circle(_Model):
    center: LatLngPoint
    radius: Radius


class Polygon(_Model):
    vertices: list[LatLngPoint] = Field(min_length=3, max_length=F3548_MAX_VERTICES)

    @model_validator(mode="after")
    def _simple(self) -> Polygon:
        check_polygon([(v.lng, v.lat) for v in self.vertices])
        return self


class Volume3D(_Model):
    outline_circle: Circle | None = None
    outline_polygon: Polygon | None = None
    altitude_lower: Altitude | None = None
    altitude_upper: Altitude | None = None

    @model_validator(mode="after")
    def _one_outline(self) -> Volume3D:
        if (self.outline_circle is None) == (self.outline_polygon is None):
            raise LimitError("exactly one of outline_circle and outline_polygon is required")
        lo, hi = self.altitude_lower, self.altitude_upper
        if lo is not None and hi is not None and not lo.value < hi.value:
            raise LimitError(f"altitude_lower ({lo.value} m) must be below altitude_upper ({hi.value} m)")
        return self


class Volume4D(_Model):
    volume: Volume3D
    time_start: Time | None = None
    time_end: Time | None = None

    @model_validator(mode="after")
    def _ordered(self) -> Volume4D:
        start, end = self.time_start, self.time_end
        if start is not None and end is not None and not end.posix > start.posix:
            raise LimitError("time_end must be after time_start")
        return self


def wire_enum(name: str, members: str, doc: str | None = None) -> type[StrEnum]:
    """The string enum ``name`` of a wire type, each member's value its name, as in every enum of the
    F3548 and flight_planning specs (``members`` space separated; ``doc``: the schema's description).
    Like Enum's own functional API, it belongs to the calling module (for pickling)."""
    module = sys._getframe(1).f_globals["__name__"]
    enum = StrEnum(name, [(member, member) for member in members.split()], module=module)
    enum.__doc__ = doc
    return enum


OperationalIntentState = wire_enum("OperationalIntentState", "Accepted Activated Nonconforming Contingent")
UssAvailabilityState = wire_enum("UssAvailabilityState", "Unknown Normal Down")


EntityID = Annotated[str, Field(min_length=1, max_length=64, description="UUID v4")]


class OperationalIntentReference(_Model):
    id: EntityID
    manager: str = Field(max_length=200)
    uss_availability: UssAvailabilityState
    version: int = Field(ge=0, le=2**31 - 1)
    state: OperationalIntentState
    ovn: str | None = Field(None, min_length=1, max_length=200)
    time_start: Time
    time_end: Time
    uss_base_url: str = Field(max_length=2000)
    subscription_id: EntityID


class OperationalIntentDetails(_Model):
    volumes: list[Volume4D] = Field(default_factory=list, max_length=MAX_INTENT_VOLUMES)
    off_nominal_volumes: list[Volume4D] = Field(default_factory=list, max_length=MAX_INTENT_VOLUMES)
    priority: int | None = Field(None, ge=-(2**31), le=2**31 - 1)


class OperationalIntent(_Model):
    reference: OperationalIntentReference
    details: OperationalIntentDetails


class SubscriptionState(_Model):
    subscription_id: EntityID
    notification_index: int = Field(ge=0, le=2**31 - 1)


class PutOperationalIntentDetailsParameters(_Model):
    """A peer's notification: intent created or updated, or deleted when ``operational_intent`` is absent."""

    operational_intent_id: EntityID
    operational_intent: OperationalIntent | None = None
    subscriptions: list[SubscriptionState] = Field(max_length=1000)


class GetOperationalIntentDetailsResponse(_Model):
    operational_intent: OperationalIntent


class QueryOperationalIntentReferenceParameters(_Model):
    area_of_interest: Volume4D | None = None


class QueryOperationalIntentReferenceResponse(_Model):
    operational_intent_references: list[OperationalIntentReference] = Field(default_factory=list)


class PutSubscriptionParameters(_Model):
    extents: Volume4D
    uss_base_url: str = Field(min_length=8, max_length=2000, pattern=r"^https?://[^\s]+[^/\s]$")
    notify_for_operational_intents: bool = True
    notify_for_constraints: bool = False


class Subscription(_Model):
    id: EntityID
    version: str
    notification_index: int
    time_start: Time | None = None
    time_end: Time | None = None
    uss_base_url: str
    notify_for_operational_intents: bool = False
    notify_for_constraints: bool = False
    implicit_subscription: bool = False
    dependent_operational_intents: list[EntityID] = Field(default_factory=list)


class PutSubscriptionResponse(_Model):
    subscription: Subscription
    operational_intent_references: list[OperationalIntentReference] = Field(default_factory=list)


class DeleteSubscriptionResponse(_Model):
    subscription: Subscription
