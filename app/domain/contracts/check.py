"""The commit check: a contract proven against what it was planned for, every violation typed.

Frames and units: footprints and corridor pieces in the airspace's local frame (metres), times POSIX
seconds, altitudes metres W84.

A contract is accepted only if every OV k meets all of these (:func:`check_contract`):

* **No-fly zones and constraints.** The OV's footprint does not meet (intersect, or come closer than
  ``zone_margin_m`` to) any NFZ or temporary constraint (a :class:`~app.domain.airspace.NoFlyZone`
  with a time window) whose time range and altitude band overlap the OV's. Time ranges and altitude
  bands overlap as open intervals (touching ones do not), the rule of the 4D intersection
  (:func:`~app.domain.volumes.intersects_4d`).
* **The reservation corridor.** The planner kept its corridor pieces (:meth:`Planner.corridor`) clear of
  everything else. The OV is covered by the corridor when some pieces each span the OV's *whole* time
  range and their union contains the footprint, and their altitude bands contain the OV's. The
  footprint's outer navigation margin (``footprint_margin_m``, added by the contract assembly around the
  fleet's ellipses) may lie outside; the fleet's footprint may not. (Conflicts with committed
  contracts are checked separately at commit, so the margin can never hide one.) (Requiring
  each covering piece to span the whole time range is what makes containment imply "conflict-free":
  another volume that meets the OV in 4D then meets a covering piece in 4D too.) No covering piece:
  the OV lies outside the corridor's time span; footprint not contained: it lies outside the corridor by
  the reported distance.
* **The intent's altitude band** contains the OV's band.
* **The route version.** The contract belongs to the route version the job simulated, and that is still
  the stored one (a retried or overtaken job must not accept the contract of a replaced route).

Each failure is a :class:`Violation` that says which OV, which rule and by how much; an empty list is
the proof. ``tolerance_m`` / ``tolerance_s`` absorb float round-off only (footprints that pass through
WGS84 storage move by micrometres; POSIX times near 1.8e9 carry about 0.2 microseconds).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from app.domain.airspace import NoFlyZone
from app.domain.occupancy import Obstacle4D
from app.domain.volumes import Contract, OperationalVolume, overlaps

CONSTRAINT_PREFIX = "constraint-"  # NFZ ids of temporary constraints (the service's convention)
TOLERANCE_M = 0.01
TOLERANCE_S = 1e-3


class ViolationKind(StrEnum):
    EMPTY = "empty_contract"
    NFZ = "nfz"
    CONSTRAINT = "constraint"
    CORRIDOR_TIME = "outside_corridor_time"
    CORRIDOR_SPACE = "outside_corridor_space"
    CORRIDOR_ALTITUDE = "outside_corridor_altitude"
    INTENT_ALTITUDE = "outside_intent_altitude"
    ROUTE_VERSION = "route_version"
    PAD = "pad_slot"  # a take-off or landing without its free vertiport pad (checked by the service)


@dataclass(frozen=True)
class Violation:
    """One broken rule: ``ov`` the OV index (None: the whole contract), ``subject`` the NFZ or constraint
    id when there is one, ``amount`` how much (metres outside, seconds late or early, m^2 shared with a
    zone), ``message`` in words."""

    kind: ViolationKind
    ov: int | None
    message: str
    subject: str | None = None
    amount: float | None = None

    def __str__(self) -> str:
        return self.message


def zone_kind(zone: NoFlyZone) -> ViolationKind:
    return ViolationKind.CONSTRAINT if zone.id.startswith(CONSTRAINT_PREFIX) else ViolationKind.NFZ


def zone_subject(zone: NoFlyZone) -> str:
    """The id a reader knows the zone by: the constraint's UUID, or the NFZ id."""
    return zone.id.removeprefix(CONSTRAINT_PREFIX)


def _span(lo: float | None, hi: float | None) -> tuple[float, float]:
    return (-math.inf if lo is None else float(lo), math.inf if hi is None else float(hi))


def zone_meets(ov: OperationalVolume, zone: NoFlyZone, margin_m: float = 0.0) -> bool:
    """True when ``zone`` is active during the OV (open intervals), overlaps its altitude band and its
    polygon meets the footprint (or comes within ``margin_m`` metres of it)."""
    if not overlaps(ov.time_start, ov.time_end, *_span(zone.time_start, zone.time_end)):
        return False
    band = _span(zone.altitude_lower_m, zone.altitude_upper_m)
    if not overlaps(ov.altitude_lower_m, ov.altitude_upper_m, *band):
        return False
    if margin_m > 0:
        return bool(shapely.dwithin(ov.footprint, zone.polygon, margin_m))
    return bool(ov.footprint.intersects(zone.polygon))


def zone_violations(contract: Contract, zones: Sequence[NoFlyZone], margin_m: float = 0.0) -> list[Violation]:
    """Every (OV, zone) pair where an NFZ or constraint meets an OV (:func:`zone_meets`)."""
    out: list[Violation] = []
    if not zones:
        return out
    tree = shapely.STRtree([z.polygon for z in zones])
    for k, ov in enumerate(contract.ovs):
        hits = (
            tree.query(ov.footprint, predicate="dwithin", distance=margin_m)
            if margin_m > 0
            else tree.query(ov.footprint, predicate="intersects")
        )
        for j in sorted(int(i) for i in hits):
            zone = zones[j]
            if not zone_meets(ov, zone, margin_m):
                continue
            kind = zone_kind(zone)
            area = _overlap_m2(ov.footprint, zone.polygon)
            what = "constraint" if kind is ViolationKind.CONSTRAINT else "NFZ"
            out.append(
                Violation(
                    kind,
                    k,
                    f"OV {k} meets {what} {zone_subject(zone)} ({zone.name}): "
                    + (
                        f"they share {area:.0f} m^2"
                        if area > 0
                        else f"{ov.footprint.distance(zone.polygon):.1f} m from it, margin {margin_m:g} m"
                    ),
                    subject=zone_subject(zone),
                    amount=area,
                )
            )
    return out


def _overlap_m2(footprint: BaseGeometry, polygon: BaseGeometry) -> float:
    """Area (m^2) that ``footprint`` and ``polygon`` share (0 when they only touch or are disjoint)."""
    return float(footprint.intersection(polygon).area)


def _outside_by(footprint: BaseGeometry, cover: BaseGeometry, tolerance_m: float) -> float:
    """0 when ``footprint`` lies in ``cover`` (within ``tolerance_m``), else the largest distance (m)
    from a vertex of the uncovered part to ``cover``."""
    if shapely.covers(cover, footprint):  # the usual case, one predicate: nothing can be left over
        return 0.0
    rest = footprint.difference(cover.buffer(tolerance_m, quad_segs=2))
    if rest.is_empty or rest.area <= 0:
        return 0.0
    coords = shapely.get_coordinates(rest)
    return float(max(shapely.distance(shapely.points(coords), cover).max(), tolerance_m))


def corridor_span(corridor: Sequence[Obstacle4D]) -> tuple[float, float]:
    """(first start, last end) of the corridor pieces, POSIX s."""
    return min(p.time_start for p in corridor), max(p.time_end for p in corridor)


def corridor_violations(
    contract: Contract,
    corridor: Sequence[Obstacle4D],
    tolerance_m: float = TOLERANCE_M,
    tolerance_s: float = TOLERANCE_S,
    margin_m: float = 0.0,
) -> list[Violation]:
    """Every OV not covered by the corridor in time, space or altitude (see the module docstring).

    ``margin_m``: the footprint margin the contract assembly added around the fleet's footprint (the
    navigation error the fleet does not model); that outer band may lie outside the corridor, the
    fleet's footprint may not (an OV is outside when it reaches more than ``margin_m`` beyond)."""
    out: list[Violation] = []
    if not corridor:
        return [Violation(ViolationKind.CORRIDOR_TIME, None, "the operation holds no reservation corridor")]
    c0, c1 = corridor_span(corridor)
    starts = np.array([p.time_start for p in corridor], dtype=float)
    ends = np.array([p.time_end for p in corridor], dtype=float)
    for k, ov in enumerate(contract.ovs):
        ids = np.flatnonzero((starts <= ov.time_start + tolerance_s) & (ends >= ov.time_end - tolerance_s))
        cover = [corridor[i] for i in ids.tolist()]
        if not cover:
            late = max(0.0, ov.time_end - c1)
            early = max(0.0, c0 - ov.time_start)
            where = (
                f"ends {late:.1f} s after the corridor"
                if late > tolerance_s
                else f"starts {early:.1f} s before the corridor"
                if early > tolerance_s
                else "is spanned by no single corridor piece"
            )
            out.append(
                Violation(
                    ViolationKind.CORRIDOR_TIME,
                    k,
                    f"OV {k} [{ov.time_start - c0:.1f}, {ov.time_end - c0:.1f}] s is outside its corridor's "
                    f"time span [0, {c1 - c0:.1f}] s: it {where}",
                    amount=max(late, early),
                )
            )
            continue
        # One piece: itself (its union is the same polygon, vertex for vertex).
        union = cover[0].footprint if len(cover) == 1 else shapely.union_all([p.footprint for p in cover])
        d = _outside_by(ov.footprint, union, tolerance_m + margin_m)
        if d > 0:
            out.append(
                Violation(
                    ViolationKind.CORRIDOR_SPACE,
                    k,
                    f"OV {k} extends {d:.1f} m outside its reservation corridor"
                    + (f" (its {margin_m:g}-m footprint margin allowed)" if margin_m > 0 else ""),
                    amount=d,
                )
            )
        lo = min(p.altitude_lower_m for p in cover)
        hi = max(p.altitude_upper_m for p in cover)
        out += _band_violation(ViolationKind.CORRIDOR_ALTITUDE, k, ov, lo, hi, tolerance_m, "its corridor's")
    return out


def altitude_violations(
    contract: Contract, intent_band: tuple[float, float], tolerance_m: float = TOLERANCE_M
) -> list[Violation]:
    """Every OV whose altitude band leaves the intent's band (metres W84)."""
    lo, hi = float(intent_band[0]), float(intent_band[1])
    out = []
    for k, ov in enumerate(contract.ovs):
        out += _band_violation(ViolationKind.INTENT_ALTITUDE, k, ov, lo, hi, tolerance_m, "the intent's band")
    return out


def _band_violation(
    kind: ViolationKind, k: int, ov: OperationalVolume, lo: float, hi: float, tolerance_m: float, whose: str
) -> list[Violation]:
    """A violation (a list of one, or none) when OV ``k``'s altitude band leaves [lo, hi] (metres W84)
    by more than ``tolerance_m``; ``whose`` names the band in the message."""
    if ov.altitude_lower_m < lo - tolerance_m or ov.altitude_upper_m > hi + tolerance_m:
        return [
            Violation(
                kind,
                k,
                f"OV {k}'s altitude band [{ov.altitude_lower_m:.1f}, {ov.altitude_upper_m:.1f}] m is "
                f"outside {whose} [{lo:.1f}, {hi:.1f}] m",
                amount=max(lo - ov.altitude_lower_m, ov.altitude_upper_m - hi),
            )
        ]
    return []


def version_violations(simulated: int, stored: int) -> list[Violation]:
    """A violation when the job simulated another route version than the stored one."""
    if int(simulated) == int(stored):
        return []
    return [
        Violation(
            ViolationKind.ROUTE_VERSION,
            None,
            f"the contract was simulated for route version {simulated}, but the stored route is version "
            f"{stored} (re-planned meanwhile)",
            amount=float(stored - simulated),
        )
    ]


@dataclass(frozen=True)
class CommitFacts:
    """What a contract is checked against at commit.

    ``corridor``: the reservation pieces of the route it was simulated for; ``zones``: the airspace's
    NFZs and the active constraints as NFZs (local metres); ``intent_band``: the intent's altitude band
    (metres W84); ``simulated_version`` / ``stored_version``: the route versions; ``zone_margin_m``:
    the distance an OV must keep from every zone (0: must not meet it); ``footprint_margin_m``: the
    OVs' navigation margin, allowed outside the corridor (see :func:`corridor_violations`).
    """

    corridor: Sequence[Obstacle4D]
    zones: Sequence[NoFlyZone]
    intent_band: tuple[float, float]
    simulated_version: int
    stored_version: int
    zone_margin_m: float = 0.0
    footprint_margin_m: float = 0.0


def check_contract(contract: Contract, facts: CommitFacts) -> list[Violation]:
    """Every violation of ``contract`` against ``facts`` (empty: the contract is proven), version first."""
    out = version_violations(facts.simulated_version, facts.stored_version)
    if not contract.ovs:
        return [*out, Violation(ViolationKind.EMPTY, None, "the contract has no OVs")]
    out += zone_violations(contract, facts.zones, facts.zone_margin_m)
    out += corridor_violations(contract, facts.corridor, margin_m=facts.footprint_margin_m)
    out += altitude_violations(contract, facts.intent_band)
    return out


def summary(violations: Sequence[Violation]) -> str:
    """One line for a rejection reason or a log: the first violation of each kind, with how many more
    of that kind there are."""
    if not violations:
        return "no violations"
    by_kind: dict[ViolationKind, list[Violation]] = {}
    for v in violations:
        by_kind.setdefault(v.kind, []).append(v)
    parts = []
    for same in by_kind.values():
        more = len(same) - 1
        parts.append(same[0].message + (f" (and {more} more like it)" if more else ""))
    return "; ".join(parts)
