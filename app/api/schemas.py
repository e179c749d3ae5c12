"""Request and response bodies (pydantic). Times RFC 3339 (UTC, 'Z'); geometry GeoJSON WGS84."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import AwareDatetime, BaseModel, ConfigDict, Field

from app.domain.airspace import format_time

Rfc3339 = str


class LonLat(BaseModel):
    model_config = ConfigDict(extra="forbid")
    lon: float = Field(ge=-180, le=180)
    lat: float = Field(ge=-90, le=90)


class MonteCarloIn(BaseModel):
    """Monte-Carlo settings of the contract (defaults from the MC_* settings)."""

    model_config = ConfigDict(extra="forbid")
    aircraft: int | None = Field(None, ge=2, le=1000)
    initial_radius_m: float | None = Field(None, ge=0, le=1000)
    speed_mode: Literal["paper", "cruise"] | None = None
    speed_spread_mps: float | None = Field(None, ge=0, le=20)
    seed: int | None = Field(None, ge=0, le=2**62)


class IntentIn(BaseModel):
    """A flight intent: origin and destination (vertiport id or lon/lat), departure window, speed."""

    model_config = ConfigDict(extra="forbid")
    origin: str | int | LonLat = Field(description="vertiport id, or {lon, lat}")
    destination: str | int | LonLat
    earliest_departure: AwareDatetime
    latest_departure: AwareDatetime
    cruise_speed_mps: float = Field(gt=0, le=100)
    owner: str = Field("anonymous", min_length=1, max_length=200)
    priority: int = Field(0, ge=0, le=100)
    aircraft_type: str | None = Field(None, min_length=1, max_length=32)
    altitude_lower_m: float | None = Field(None, ge=-500, le=10_000)
    altitude_upper_m: float | None = Field(None, ge=-500, le=10_000)
    monte_carlo: MonteCarloIn | None = None


class LineStringGeo(BaseModel):
    type: Literal["LineString"] = "LineString"
    coordinates: list[list[float]]


class PolygonGeo(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["Polygon"]
    coordinates: list[list[list[float]]] = Field(min_length=1)


class WaypointEta(BaseModel):
    lon: float
    lat: float
    eta: Rfc3339
    eta_early: Rfc3339
    eta_late: Rfc3339


class JobLink(BaseModel):
    id: int
    href: str
    stage: str | None
    progress: int


class ReplanOut(BaseModel):
    cause: str = Field(description="constraint, airspace or modification")
    constraint_id: str | None = None
    reason: str | None = None
    since: Rfc3339 | None = None


class FlaggedOut(BaseModel):
    reason: str
    constraint_id: str | None = None
    since: Rfc3339 | None = None


class OperationChangeIn(BaseModel):
    """A changed intent: the current OVN and at least one field (the others keep their values)."""

    model_config = ConfigDict(extra="forbid")
    ovn: str = Field(min_length=1, max_length=200, description="the OVN you last saw: 409 when it is stale")
    earliest_departure: AwareDatetime | None = None
    latest_departure: AwareDatetime | None = None
    cruise_speed_mps: float | None = Field(None, gt=0, le=100)
    altitude_lower_m: float | None = Field(None, ge=-500, le=20000)
    altitude_upper_m: float | None = Field(None, ge=-500, le=20000)
    priority: int | None = Field(None, ge=0, le=100)


class OperationOut(BaseModel):
    id: str
    state: str
    owner: str
    ovn: str
    priority: int
    origin: dict[str, Any]
    destination: dict[str, Any]
    earliest_departure: Rfc3339
    latest_departure: Rfc3339
    cruise_speed_mps: float
    aircraft_type: str
    altitude_lower_m: float
    altitude_upper_m: float
    route: LineStringGeo | None
    departure: Rfc3339 | None
    arrival: Rfc3339 | None
    etas: list[WaypointEta]
    length_m: float | None
    replans: int
    rejection_reason: str | None
    created_at: Rfc3339
    updated_at: Rfc3339
    decided_at: Rfc3339 | None
    job: JobLink | None
    flight_model: dict[str, Any] | None = Field(
        None,
        description="the contract's promise: speeds, take-off disc, schedule tolerance, band, x, OV window",
    )
    contract: str | None = Field(description="link to the contract once Accepted")
    links: dict[str, str]
    route_version: int = Field(1, description="bumped by every (re-)plan of the route")
    contract_route_version: int | None = Field(None, description="the route version of the contract")
    replan: ReplanOut | None = Field(
        None, description="a pending re-plan (the contract in force stays valid until the new one commits)"
    )
    flagged: FlaggedOut | None = Field(None, description="an airspace change met this flight (not moved)")


class OperationList(BaseModel):
    operations: list[OperationOut]


class JobOut(BaseModel):
    id: int
    state: str = Field(description="procrastinate status: todo, doing, succeeded, failed, cancelled, aborted")
    stage: str | None
    progress: int = Field(ge=0, le=100)
    attempts: int
    operation: str | None
    operation_state: str | None


class ConstraintIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=200)
    geometry: PolygonGeo
    time_start: AwareDatetime
    time_end: AwareDatetime
    altitude_lower_m: float | None = None
    altitude_upper_m: float | None = None
    owner: str = Field("anonymous", min_length=1, max_length=200)


class AirspaceOut(BaseModel):
    id: int
    name: str
    vertiports: list[str]
    nfzs: int
    imported_at: Rfc3339
    affected_operations: list[dict[str, Any]] = Field(
        default_factory=list, description="operations the new NFZs meet: re-planned or flagged"
    )


class Health(BaseModel):
    status: str
    checks: dict[str, Any] = {}


def t(value: float | None) -> str | None:
    return None if value is None else format_time(value)
