"""Records of the airspace: 4D extents, temporary constraints, the airspace in force (WGS84 lon/lat,
POSIX seconds, metres W84). Pure values, like :mod:`app.services.records.operations`, which they stand
beside."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any
from uuid import UUID

from shapely.geometry import Polygon


@dataclass(frozen=True)
class Extent4D:
    """A 4D extent: a WGS84 lon/lat ``area``, the time range [time_start, time_end) in POSIX seconds and an
    altitude band in metres W84 (None: unbounded on that side). What the 4D queries and constraints take."""

    area: Polygon
    time_start: float
    time_end: float
    altitude_lower_m: float | None = None
    altitude_upper_m: float | None = None

    def problems(self, area_name: str = "area") -> list[str]:
        """Why the extent is empty or malformed (an empty list when it is usable)."""
        out = []
        if not self.area.is_valid or self.area.area <= 0:
            out.append(f"{area_name} must be a valid polygon with non-zero area")
        if not self.time_end > self.time_start:
            out.append("time_end must be after time_start")
        lo, hi = self.altitude_lower_m, self.altitude_upper_m
        if lo is not None and hi is not None and lo >= hi:
            out.append("altitude_lower_m must be below altitude_upper_m")
        return out


@dataclass(frozen=True)
class ConstraintRecord:
    """A temporary NFZ (WGS84 polygon) with a time window and an optional altitude band."""

    id: UUID
    name: str
    owner: str
    polygon: Polygon
    time_start: float
    time_end: float
    altitude_lower_m: float | None
    altitude_upper_m: float | None
    created_at: float
    deleted_at: float | None
    seq: int

    @property
    def extent(self) -> Extent4D:
        """Where and when the constraint holds."""
        return Extent4D(
            self.polygon, self.time_start, self.time_end, self.altitude_lower_m, self.altitude_upper_m
        )

    def over(self, extent: Extent4D) -> ConstraintRecord:
        """This constraint holding over ``extent`` instead."""
        return replace(
            self,
            polygon=extent.area,
            time_start=extent.time_start,
            time_end=extent.time_end,
            altitude_lower_m=extent.altitude_lower_m,
            altitude_upper_m=extent.altitude_upper_m,
        )


@dataclass(frozen=True)
class AirspaceState:
    """The locked singleton row: change sequence and the airspace in force."""

    seq: int
    airspace_version: int
    airspace_id: int | None


@dataclass(frozen=True)
class StoredAirspace:
    id: int
    name: str
    scenario: dict[str, Any]
    clearance_m: float
    imported_at: float
