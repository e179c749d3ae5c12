"""Records of the flight_planning v1 interface and of F3548 USS reports (no ORM, no HTTP).

Times are POSIX seconds. ``as_planned`` is the flight plan as planned, in the interface's JSON shape.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any
from uuid import UUID


@dataclass(frozen=True)
class FlightPlanRecord:
    """A test driver's flight plan and the operation it is (``operation_id`` kept across modifications)."""

    id: UUID
    owner: str
    operation_id: UUID | None
    usage_state: str
    uas_state: str
    execution_style: str
    planning_result: str
    flight_plan_status: str
    priority: int
    as_planned: dict[str, Any] = field(default_factory=dict)
    created_at: float = 0.0
    updated_at: float = 0.0


@dataclass(frozen=True)
class UserNotificationRecord:
    """Something the virtual user was shown: when, what, and the conflicts it told of."""

    observed_at: float
    message: str
    conflicts: str = "Unknown"
    flight_plan_id: UUID | None = None
