"""Records <-> table rows, generated from the record's dataclass fields and the table's columns.

A field maps to the column of the same name, converted by the column's type: ``DateTime`` <-> POSIX
seconds, ``Geometry`` <-> shapely (WGS84 lon/lat), ``StrEnum`` fields <-> their text value. Fields
``time_start``/``time_end`` map to a ``during`` range column [start, end). Anything else (a record field
stored in several columns, a derived flag) is passed by the caller as an override.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import types
import typing
from typing import Any, TypeVar

from geoalchemy2 import Geometry, WKBElement, WKTElement
from sqlalchemy import DateTime, Row, Table

from app.adapters.db.convert import from_dt, geom, range_bounds, shape, to_dt, trange

R = TypeVar("R")
_SPAN = ("time_start", "time_end")


def row_values(rec: Any, table: Table, **overrides: Any) -> dict[str, Any]:
    """Column values of a record (a dataclass instance) for an INSERT/UPDATE of ``table``."""
    values: dict[str, Any] = {}
    for f in dataclasses.fields(rec):
        if f.name in table.c and f.name not in overrides:
            values[f.name] = _to_column(table.c[f.name].type, getattr(rec, f.name))
    if "during" in table.c and all(hasattr(rec, n) for n in _SPAN):
        values["during"] = trange(rec.time_start, rec.time_end)
    values.update(overrides)
    return values


def record(cls: type[R], row: Row, **overrides: Any) -> R:
    """A record of dataclass ``cls`` from a row (fields absent from the row keep their defaults)."""
    m = row._mapping
    span = range_bounds(m["during"]) if "during" in m else None
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if f.name in overrides:
            continue
        if span is not None and f.name in _SPAN:
            kwargs[f.name] = float(span[_SPAN.index(f.name)] or 0.0)
        elif f.name in m:
            kwargs[f.name] = _from_column(m[f.name], _hints(cls)[f.name])
    kwargs.update(overrides)
    return cls(**kwargs)


def _to_column(column_type: Any, value: Any) -> Any:
    if value is None:
        return None
    if isinstance(column_type, DateTime):
        return to_dt(value)
    if isinstance(column_type, Geometry):
        return geom(value)
    if isinstance(value, enum.Enum):
        return value.value
    return value


def _from_column(value: Any, hint: Any) -> Any:
    kinds = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    if value is None:
        return 0.0 if float in kinds and type(None) not in kinds else None
    if hasattr(value, "timestamp"):
        return from_dt(value)
    if isinstance(value, WKBElement | WKTElement):
        return shape(value)
    for k in kinds:
        if isinstance(k, type) and issubclass(k, enum.Enum):
            return k(value)
    return value


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)
