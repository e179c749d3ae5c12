"""What a flight_planning request is checked against: its area, our operations, foreign intents, NFZs.

The area of a flight plan (``basic_information.area``, interface Volume4Ds) becomes F3548 Volume4Ds
(WGS84 lon/lat, metres W84, POSIX seconds; a circle becomes a 32-gon that contains it). Conflicts are
decided with GEN0500's explicit tolerance (:func:`app.domain.f3548_rules.volumes_conflict`) against

* our other operations' volumes (contracts, reservations and off-nominal volumes, with their
  priorities), from the 4D-indexed ``volumes`` table;
* the foreign intents we know (nominal and off-nominal volumes, with their priorities);
* the airspace's NFZs and the active constraints (time window and altitude band when they have one).

A pre-existing conflict is one that the operation's current nominal volumes already have with the
same intent (the table's relief for a modified Activated intent).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any
from uuid import UUID

import shapely

from app.domain import f3548_rules as rules
from app.domain.airspace import Airspace
from app.domain.volume4d import Volume4D, Volume4DError, from_polygon_wgs84
from app.services.conversions import PREFILTER_MARGIN_DEG
from app.services.ports import UnitOfWork
from app.services.records.airspace import Extent4D
from app.services.records.operations import OperationState, VolumeKind, VolumeQuery, VolumeRecord

#: Vertical slack of the database prefilter (metres): wider than GEN0500's 5-mm decision point.
ALTITUDE_SLACK_M = 0.05


class NotSupportedArea(Exception):
    """The area uses something the service does not support (e.g. SFC or take-off altitudes)."""


class InvalidArea(Exception):
    """The area cannot make an operational intent (missing times or altitudes, bad geometry)."""


@dataclass(frozen=True)
class ParsedArea:
    volumes: list[Volume4D]
    vertices: int  # OPIN0020 count: polygon vertices, 1 per circle


def parse_area(area: Sequence[dict[str, Any]]) -> ParsedArea:
    """The flight plan's area as bounded Volume4Ds; raises NotSupportedArea or InvalidArea."""
    out: list[Volume4D] = []
    vertices = 0
    for k, d in enumerate(area):
        where = f"basic_information.area[{k}]"
        vol = d.get("volume") or {}
        for side in ("altitude_lower", "altitude_upper"):
            alt = vol.get(side)
            if alt is None:
                raise InvalidArea(f"{where}.volume.{side} is required")
            if alt.get("reference") != "W84":
                raise NotSupportedArea(
                    f"{where}.volume.{side}: only W84 altitudes are supported, not {alt.get('reference')}"
                )
        if d.get("time_start") is None or d.get("time_end") is None:
            raise InvalidArea(f"{where}: time_start and time_end are required")
        try:
            v = Volume4D.from_f3548(d)
        except Volume4DError as exc:
            raise InvalidArea(f"{where}: {exc}") from None
        if not v.time_end > v.time_start:
            raise InvalidArea(f"{where}: time_end must be after time_start")
        if not v.altitude_upper > v.altitude_lower:
            raise InvalidArea(f"{where}: altitude_upper must be above altitude_lower")
        poly = v.polygon_wgs84()
        if not poly.is_valid or poly.area <= 0:
            raise InvalidArea(f"{where}: the outline is not a simple polygon with an area")
        vertices += 1 if vol.get("outline_circle") is not None else len(v.outline)
        out.append(v)
    return ParsedArea(out, vertices)


def to_wire(volumes: Iterable[Volume4D]) -> list[dict[str, Any]]:
    """Volume4Ds in the interface's (and F3548's) JSON shape."""
    return [v.to_f3548() for v in volumes]


def volume_records(
    operation_id: UUID, volumes: Sequence[Volume4D], kind: VolumeKind, first_ordinal: int = 0
) -> list[VolumeRecord]:
    """Our stored form of a flight plan's volumes (footprints WGS84, no ellipses: the driver gave them)."""
    return [
        VolumeRecord(
            operation_id=operation_id,
            kind=kind,
            ordinal=first_ordinal + i,
            footprint=v.polygon_wgs84(),
            time_start=v.time_start,
            time_end=v.time_end,
            altitude_lower_m=v.altitude_lower,
            altitude_upper_m=v.altitude_upper,
        )
        for i, v in enumerate(volumes)
    ]


def as_volume4d(rec: VolumeRecord) -> Volume4D:
    return from_polygon_wgs84(
        rec.footprint, rec.altitude_lower_m, rec.altitude_upper_m, rec.time_start, rec.time_end
    )


def _envelope(volumes: Sequence[Volume4D]) -> Extent4D:
    """A 4D extent holding ``volumes``, widened by the prefilter margins."""
    hull = shapely.union_all([v.polygon_wgs84() for v in volumes]).convex_hull
    return Extent4D(
        hull.buffer(PREFILTER_MARGIN_DEG),
        min(v.time_start for v in volumes),
        max(v.time_end for v in volumes),
        min(v.altitude_lower for v in volumes) - ALTITUDE_SLACK_M,
        max(v.altitude_upper for v in volumes) + ALTITUDE_SLACK_M,
    )


def conflicts(
    uow: UnitOfWork,
    new: Sequence[Volume4D],
    old: Sequence[Volume4D],
    exclude_operation: UUID | None,
) -> list[rules.ConflictFact]:
    """Every intent (ours or foreign) that ``new`` conflicts with, and whether ``old`` already did."""
    if not new:
        return []
    envelope = _envelope(new)
    facts: list[rules.ConflictFact] = []
    kinds = tuple(VolumeKind)  # contracts, reservations and off-nominal volumes alike
    hits = uow.volumes.query_4d(VolumeQuery(envelope, kinds, limit=100_000), exclude_operation)
    by_op: dict[UUID, list[Volume4D]] = {}
    for rec in hits:
        by_op.setdefault(rec.operation_id, []).append(as_volume4d(rec))
    for op_id in sorted(by_op, key=str):
        op = uow.operations.get(op_id)
        if op is None or op.state in (OperationState.REJECTED, OperationState.CANCELLED):
            continue
        theirs = by_op[op_id]
        if rules.any_conflict(new, theirs):
            facts.append(rules.ConflictFact(str(op_id), int(op.priority), rules.any_conflict(old, theirs)))
    for foreign in uow.foreign_intents.overlapping(envelope.area, envelope.time_start, envelope.time_end):
        theirs = [Volume4D.from_f3548(d) for d in foreign.volumes]
        if rules.any_conflict(new, theirs):
            key = f"{foreign.manager}:{foreign.id}"
            facts.append(rules.ConflictFact(key, int(foreign.priority), rules.any_conflict(old, theirs)))
    return facts


def airspace_hits(airspace: Airspace | None, volumes: Sequence[Volume4D]) -> list[str]:
    """Names of the NFZs and active constraints that the volumes meet (in time and altitude too)."""
    if airspace is None:
        return []
    out = []
    for z in airspace.nfzs:
        lo = -math.inf if z.altitude_lower_m is None else z.altitude_lower_m
        hi = math.inf if z.altitude_upper_m is None else z.altitude_upper_m
        for v in volumes:
            if not z.active_during(v.time_start, v.time_end):
                continue
            if v.altitude_lower >= hi or v.altitude_upper <= lo:
                continue
            if shapely.intersects(z.polygon_wgs84, v.polygon_wgs84()):
                out.append(z.name or z.id)
                break
    return out


def parse_extent(d: dict[str, Any]) -> Volume4D:
    """A clear-area extent: unbounded sides allowed; a non-W84 altitude side is taken as unbounded
    (clearing more than asked is the safe side for a test director)."""
    vol = dict(d.get("volume") or {})
    for side in ("altitude_lower", "altitude_upper"):
        alt = vol.get(side)
        if alt is not None and alt.get("reference") != "W84":
            vol.pop(side)
    try:
        return Volume4D.from_f3548({**d, "volume": vol})
    except Volume4DError as exc:
        raise InvalidArea(f"extent: {exc}") from None
