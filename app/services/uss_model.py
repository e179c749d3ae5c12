"""Records of the USS-to-USS side (ASTM F3548-21): foreign intents and peer subscriptions.

Geometry WGS84 lon/lat (shapely, degrees); times POSIX seconds; altitudes metres W84. Volumes are kept
as F3548 ``Volume4D`` dicts, exactly as published by their USS.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any
from uuid import UUID

from shapely.geometry import Polygon

F3548_STATES = ("Accepted", "Activated", "Nonconforming", "Contingent")


@dataclass(frozen=True)
class ForeignIntentRecord:
    """Another USS's operational intent (its nominal and off-nominal volumes are obstacles to us)."""

    id: UUID
    manager: str
    uss_base_url: str
    ovn: str
    version: int
    state: str
    priority: int
    time_start: float
    time_end: float
    extent: Polygon
    volumes: list[dict[str, Any]] = field(default_factory=list)
    deleted: bool = False
    seq: int = 0


@dataclass(frozen=True)
class SubscriptionRecord:
    """A peer USS's area of interest: we notify ``uss_base_url`` of our intents intersecting it."""

    id: UUID
    owner: str
    uss_base_url: str
    extents: dict[str, Any]
    area: Polygon
    time_start: float
    time_end: float
    altitude_lower_m: float
    altitude_upper_m: float
    notify_for_operational_intents: bool = True
    notification_index: int = 0
    version: int = 1
