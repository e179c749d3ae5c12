"""Conversions between records and column values (WKT/WKB geometry, timestamps, ranges)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from geoalchemy2 import WKBElement, WKTElement
from geoalchemy2.shape import to_shape
from shapely.geometry.base import BaseGeometry
from sqlalchemy import ColumnElement, any_, func, literal
from sqlalchemy.dialects.postgresql import ARRAY, Range
from sqlalchemy.dialects.postgresql import UUID as PG_UUID


def to_dt(t: float | None) -> datetime | None:
    return None if t is None else datetime.fromtimestamp(float(t), UTC)


def from_dt(dt: datetime | None) -> float | None:
    return None if dt is None else dt.timestamp()


def geom(g: BaseGeometry) -> WKTElement:
    return WKTElement(g.wkt, srid=4326)


def shape(value: Any) -> BaseGeometry:
    if isinstance(value, WKBElement | WKTElement):
        return to_shape(value)
    raise TypeError(f"not a geometry column value: {value!r}")


def trange(t0: float, t1: float) -> Range:
    """A closed-open time range [t0, t1)."""
    return Range(to_dt(t0), to_dt(t1), bounds="[)")


def meets(
    geometry: ColumnElement[Any], during: ColumnElement[Any], area: BaseGeometry, t0: float, t1: float
) -> tuple[ColumnElement[bool], ColumnElement[bool]]:
    """The conditions "``geometry`` intersects ``area`` (WGS84)" and "``during`` overlaps [t0, t1)"
    (POSIX s), in the form the GiST indexes on (geometry, during) serve."""
    area_geom = func.ST_GeomFromText(literal(area.wkt), 4326)
    return func.ST_Intersects(geometry, area_geom), during.op("&&")(trange(t0, t1))


def range_bounds(r: Range | None) -> tuple[float | None, float | None]:
    if r is None:
        return None, None
    return from_dt(r.lower), from_dt(r.upper)


def in_uuids(column: Any, ids: list[Any]) -> ColumnElement[bool]:
    """``column = ANY(:ids)``: one array parameter, not a placeholder per id (a rebuild passes every
    live operation's)."""
    return column == any_(literal(ids, ARRAY(PG_UUID(as_uuid=True))))
