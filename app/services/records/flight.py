"""Records of the operation in flight: position reports, operator events, conformance book-keeping.

Positions WGS84 lon/lat (degrees); times POSIX seconds; altitudes metres W84; speeds m/s; track
degrees clockwise from true north.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any
from uuid import UUID


@dataclass(frozen=True)
class PositionReport:
    """One position report as the aircraft sent it (the optional fields None when not given)."""

    time: float
    lon: float
    lat: float
    altitude_m: float
    ground_speed_mps: float | None = None
    track_deg: float | None = None
    accuracy_h_m: float | None = None
    accuracy_v_m: float | None = None


@dataclass(frozen=True, kw_only=True)
class TelemetryRecord(PositionReport):
    """One stored position report of an operation: the report, the monitor's verdict, when it came."""

    operation_id: UUID
    conforming: bool = True
    received_at: float | None = None


@dataclass(frozen=True)
class OperatorEvent:
    """One event of an operator's stream; ``id`` orders the stream (SSE ``Last-Event-ID``)."""

    id: int
    owner: str
    operation_id: UUID | None
    kind: str
    payload: dict[str, Any] = field(default_factory=dict)
    time: float = 0.0


@dataclass(frozen=True)
class FlightStatus:
    """The conformance columns of an operation (None: not yet, or not applicable)."""

    flight_model: dict[str, Any] | None = None
    activated_at: float | None = None
    ended_at: float | None = None
    last_report_at: float | None = None
    nonconforming_since: float | None = None
    conformance_reason: str | None = None
