"""F3548 ``GET /uss/v1/operational_intents/{id}/telemetry``: the newest position of an off-nominal intent.

Shaped as ``GetOperationalIntentTelemetryResponse`` (utm.yaml): ``time_measured``, ``position`` (WGS84
degrees, altitude metres W84, accuracy as the F3548 NACp / GVA enumerations) and ``velocity`` (ground
speed m/s, track degrees from true north; 360 when unknown). Only Nonconforming and Contingent intents
provide telemetry (409 otherwise); one without any report gives 412.
"""

from __future__ import annotations

import time
from typing import Any
from uuid import UUID

from app.domain.volume4d import f3548_time
from app.services.context import ServiceContext
from app.services.errors import Conflict, NotFound, ServiceError
from app.services.records.operations import OperationState

OFF_NOMINAL = (OperationState.NONCONFORMING, OperationState.CONTINGENT)
# (upper bound in metres, enum value), tightest first
HORIZONTAL = (
    (1.0, "HA1m"),
    (3.0, "HA3m"),
    (10.0, "HA10m"),
    (30.0, "HA30m"),
    (92.6, "HA005NM"),
    (185.2, "HA01NM"),
    (555.6, "HA03NM"),
    (926.0, "HA05NM"),
    (1852.0, "HA1NM"),
    (3704.0, "HA2NM"),
    (7408.0, "HA4NM"),
    (18520.0, "HA10NM"),
)
VERTICAL = (
    (1.0, "VA1m"),
    (3.0, "VA3m"),
    (10.0, "VA10m"),
    (25.0, "VA25m"),
    (45.0, "VA45m"),
    (150.0, "VA150m"),
)


class NoTelemetry(ServiceError):
    """No telemetry data is available (F3548: 412)."""

    title = "Precondition failed"


def accuracy_h(metres: float | None) -> str:
    if metres is None:
        return "HAUnknown"
    return next((name for bound, name in HORIZONTAL if metres <= bound), "HA10NMPlus")


def accuracy_v(metres: float | None) -> str:
    if metres is None:
        return "VAUnknown"
    return next((name for bound, name in VERTICAL if metres <= bound), "VA150mPlus")


def get_telemetry(ctx: ServiceContext, intent_id: UUID, next_in_s: float = 1.0) -> dict[str, Any]:
    """The ``GetOperationalIntentTelemetryResponse`` of one of our off-nominal intents."""
    with ctx.uow() as uow:
        op = uow.operations.get(intent_id)
        if op is None:
            raise NotFound(f"operational intent {intent_id} not found")
        if op.state not in OFF_NOMINAL:
            raise Conflict(f"operational intent {intent_id} is {op.state.value}: no telemetry is provided")
        rec = uow.telemetry.latest(intent_id)
    if rec is None:
        raise NoTelemetry(f"operational intent {intent_id}: no telemetry data is available")
    velocity: dict[str, Any] = {"speed": float(rec.ground_speed_mps or 0.0), "units_speed": "MetersPerSecond"}
    velocity["track"] = float(rec.track_deg) if rec.track_deg is not None else 360.0
    return {
        "operational_intent_id": str(intent_id),
        "telemetry": {
            "time_measured": f3548_time(rec.time),
            "position": {
                "longitude": rec.lon,
                "latitude": rec.lat,
                "accuracy_h": accuracy_h(rec.accuracy_h_m),
                "accuracy_v": accuracy_v(rec.accuracy_v_m),
                "extrapolated": False,
                "altitude": {"value": rec.altitude_m, "reference": "W84", "units": "M"},
            },
            "velocity": velocity,
        },
        "next_telemetry_opportunity": f3548_time(time.time() + next_in_s),
    }
