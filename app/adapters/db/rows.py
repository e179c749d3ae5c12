"""Records <-> table rows, generated from the record's dataclass fields and the table's columns.

A field maps to the column of the same name, converted by the column's type: ``DateTime`` <-> POSIX
seconds, ``Geometry`` <-> shapely (WGS84 lon/lat), ``StrEnum`` fields <-> their text value. Fields
``time_start``/``time_end`` map to a ``during`` range column [start, end). A field holding an optional
record of its own (``replan: PendingReplan | None``) is embedded: its fields map to the columns
``<field>_<name>`` (``replan_cause``, ...), and all of them NULL reads back as None. Anything else (a
record field stored in several columns in another way, a derived flag) is passed by the caller as an
override.
"""

from __future__ import annotations

import dataclasses
import enum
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
        if f.name in overrides:
            continue
        value, inner = getattr(rec, f.name), _embedded(type(rec), f.name)
        columns = (
            [] if inner is None else [(f"{f.name}_{sub.name}", sub.name) for sub in dataclasses.fields(inner)]
        )
        if columns and all(c in table.c for c, _ in columns):
            for column, sub_name in columns:
                part = None if value is None else getattr(value, sub_name)
                values[column] = _to_column(table.c[column].type, part)
        elif f.name in table.c:
            values[f.name] = _to_column(table.c[f.name].type, value)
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
        inner = _embedded(cls, f.name)
        if inner is not None and all(f"{f.name}_{sub.name}" in m for sub in dataclasses.fields(inner)):
            kwargs[f.name] = _embedded_record(inner, f.name, m)
        elif span is not None and f.name in _SPAN:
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


_HINTS: dict[type, dict[str, Any]] = {}  # record class -> its resolved field types (classes are few)


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


_EMBEDDED: dict[tuple[type, str], type | None] = {}


def _embedded(cls: type, name: str) -> type | None:
    """The record type of field ``name`` of ``cls`` when it is ``SomeRecord | None`` (else None)."""
    key = (cls, name)
    if key not in _EMBEDDED:
        hint = _hints(cls)[name]
        kinds = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
        inner = [k for k in kinds if k is not type(None)]
        one = len(inner) == 1 and dataclasses.is_dataclass(inner[0]) and isinstance(inner[0], type)
        _EMBEDDED[key] = inner[0] if one else None
    return _EMBEDDED[key]


def _embedded_record(inner: type, prefix: str, m: Any) -> Any:
    """The embedded record stored in the columns ``<prefix>_<field>`` of row mapping ``m`` (None when
    they are all NULL)."""
    raw = {sub.name: m[f"{prefix}_{sub.name}"] for sub in dataclasses.fields(inner)}
    if all(v is None for v in raw.values()):
        return None
    hints = _hints(inner)
    return inner(**{k: _from_column(v, hints[k]) for k, v in raw.items()})
