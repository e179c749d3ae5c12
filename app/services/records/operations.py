"""Records the use cases exchange with the repositories and the API (no ORM, no HTTP).

Geometry in records is WGS84 lon/lat (shapely, degrees); times are POSIX seconds; altitudes metres W84.
The adapters may import this module (the records), and no other part of ``app.services``
(import-linter contract "Adapters do not import the use cases").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any
from uuid import UUID

from shapely.geometry import Polygon

from app.services.records.airspace import Extent4D


class OperationState(StrEnum):
    """The life of an operation. ``Planned``: route and reservation stored, contract pending.

    Accepted (contract committed) -> Activated (flying, conforming) <-> Nonconforming -> Contingent;
    a flight ends Ended; Rejected and Cancelled end it before. The F3548 states of a published intent
    are Accepted, Activated, Nonconforming and Contingent.
    """

    PLANNED = "Planned"
    ACCEPTED = "Accepted"
    ACTIVATED = "Activated"
    NONCONFORMING = "Nonconforming"
    CONTINGENT = "Contingent"
    ENDED = "Ended"
    REJECTED = "Rejected"
    CANCELLED = "Cancelled"

    @property
    def live(self) -> bool:
        """True while the operation occupies airspace (reservation, contract or off-nominal volumes)."""
        return self in _LIVE

    @property
    def published(self) -> bool:
        """True while the operation is an F3548 operational intent (Accepted or in flight)."""
        return self in _PUBLISHED

    @property
    def in_flight(self) -> bool:
        """Activated, Nonconforming or Contingent."""
        return self in _IN_FLIGHT

    @property
    def decided(self) -> bool:
        return self is not OperationState.PLANNED


_IN_FLIGHT = frozenset({OperationState.ACTIVATED, OperationState.NONCONFORMING, OperationState.CONTINGENT})
_PUBLISHED = frozenset({OperationState.ACCEPTED}) | _IN_FLIGHT
_LIVE = frozenset({OperationState.PLANNED}) | _PUBLISHED

CONTRACT_TASK = "generate_contract"  # the queued task that decides a Planned operation


class JobStage(StrEnum):
    """Progress of an operation's contract job, as reported on the operation."""

    QUEUED = "queued"
    SIMULATING = "simulating"
    COMMITTING = "committing"
    REPLANNED = "replanned"
    DONE = "done"


class VolumeKind(StrEnum):
    CONTRACT = "contract"
    RESERVATION = "reservation"
    OFF_NOMINAL = "off_nominal"  # F3548 off-nominal volumes of a Nonconforming / Contingent flight


@dataclass(frozen=True)
class Endpoint:
    """An origin or destination: a vertiport id, or a WGS84 lon/lat point."""

    vertiport: str | None = None
    lon: float | None = None
    lat: float | None = None


@dataclass(frozen=True)
class Intent:
    """What an operator asks for. Times POSIX seconds; speed m/s; altitudes metres W84."""

    origin: Endpoint
    destination: Endpoint
    earliest_departure: float
    latest_departure: float
    cruise_speed_mps: float
    owner: str = "anonymous"
    priority: int = 0
    aircraft_type: str | None = None
    altitude_lower_m: float | None = None
    altitude_upper_m: float | None = None
    monte_carlo: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class RouteRecord:
    """A stored route: WGS84 waypoints and their ETAs (cruise, early, late) in POSIX seconds."""

    waypoints_wgs84: list[list[float]]
    eta: list[float]
    eta_early: list[float]
    eta_late: list[float]
    departure: float
    length_m: float
    cruise_speed_mps: float


@dataclass(frozen=True)
class PendingReplan:
    """A re-plan the contract job has still to decide (issue 14); an Accepted operation's old contract
    stays in force until the new one commits. ``cause``: 'constraint', 'airspace' or 'modification';
    ``at``: since when (POSIX s); ``previous`` (a modification): the intent and route to restore if the
    change cannot be contracted. Stored in the operation's ``replan_*`` columns."""

    cause: str
    at: float
    reason: str | None = None
    constraint_id: UUID | None = None
    previous: dict[str, Any] | None = None


@dataclass(frozen=True)
class Flag:
    """An in-flight operation an airspace change met: flagged, not moved (``at`` POSIX s). Stored in the
    operation's ``flagged_*`` columns."""

    reason: str
    at: float
    constraint_id: UUID | None = None


@dataclass(frozen=True)
class OperationRecord:
    id: UUID
    owner: str
    state: OperationState
    ovn: str
    version: int
    priority: int
    intent: dict[str, Any]
    origin_ref: str | None
    destination_ref: str | None
    origin_lonlat: tuple[float, float]
    destination_lonlat: tuple[float, float]
    earliest_departure: float
    latest_departure: float
    cruise_speed_mps: float
    aircraft_type: str
    altitude_lower_m: float
    altitude_upper_m: float
    monte_carlo: dict[str, Any]
    route: RouteRecord | None
    departure: float | None
    arrival: float | None
    created_at: float
    updated_at: float
    deadline_at: float
    seq: int
    # the contract job and the decision; the defaults are the columns' (no job yet, undecided)
    job_id: int | None = None
    job_stage: JobStage | None = None
    job_progress: int = 0
    replans: int = 0
    rejection_reason: str | None = None
    decided_at: float | None = None
    flight_model: dict[str, Any] | None = None  # the contract's promise (app.domain.flight.model JSON)
    # airspace changes and modifications (issue 14): every stored route has the next ``route_version``;
    # ``contract_route_version`` is the committed contract's. ``route_stale``: a change met the stored
    # route, re-plan before simulating.
    route_version: int = 1
    contract_route_version: int | None = None
    route_stale: bool = False
    replan: PendingReplan | None = None
    flagged: Flag | None = None

    @property
    def contract_pending(self) -> bool:
        """The contract job has a decision to make: Planned, or Accepted with a re-plan pending."""
        if self.state is OperationState.PLANNED:
            return True
        return self.state is OperationState.ACCEPTED and self.replan is not None


@dataclass(frozen=True)
class VolumeQuery:
    """The 4D query: the stored volumes of ``kinds`` meeting ``extent``, in id order, at most ``limit``."""

    extent: Extent4D
    kinds: tuple[VolumeKind, ...] = (VolumeKind.CONTRACT, VolumeKind.RESERVATION)
    limit: int = 1000


@dataclass(frozen=True)
class VolumeRecord:
    """One stored volume. ``ellipses``: [{t, mean: [lon, lat], cov: [[m^2]] (local east/north), z}]."""

    operation_id: UUID
    kind: VolumeKind
    ordinal: int
    footprint: Polygon
    time_start: float
    time_end: float
    altitude_lower_m: float
    altitude_upper_m: float
    ellipses: list[dict[str, Any]] = field(default_factory=list)
    id: int | None = None


@dataclass(frozen=True)
class JobStatus:
    """A contract job: procrastinate's status plus the stage and progress the task reports."""

    id: int
    status: str
    attempts: int
    operation_id: UUID | None
    stage: JobStage | None
    progress: int
    operation_state: OperationState | None


# -------------------------------------------------------------------- USS-to-USS side (ASTM F3548-21)
# Foreign intents and peer subscriptions. Volumes are kept as F3548 ``Volume4D`` dicts, as published.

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
