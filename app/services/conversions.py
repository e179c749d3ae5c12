"""Domain objects <-> records: local-frame shapely/numpy inside, WGS84 records outside.

Ellipse data is stored frame-free: the mean as WGS84 lon/lat, the covariance in local east/north m^2,
so a later airspace with another local frame can still rebuild the ellipses.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from typing import Any
from uuid import UUID

import numpy as np
from shapely.geometry.base import BaseGeometry

from app.domain.airspace import NoFlyZone
from app.domain.geo import LocalFrame
from app.domain.occupancy import Obstacle4D, obstacles_from_contract
from app.domain.planning.route import Route
from app.domain.volume4d import PREFILTER_MARGIN_DEG as PREFILTER_MARGIN_DEG  # (re-exported)
from app.domain.volume4d import Volume4D
from app.domain.volumes import Contract, Ellipse, OperationalVolume
from app.services.records.airspace import ConstraintRecord
from app.services.records.operations import ForeignIntentRecord, RouteRecord, VolumeKind, VolumeRecord

FOREIGN_PREFIX = "foreign:"  # occupancy owner prefix of other USSs' intents


def route_record(route: Route, frame: LocalFrame) -> RouteRecord:
    """A domain :class:`~app.domain.planning.route.Route` as a WGS84 record."""
    return RouteRecord(
        waypoints_wgs84=route.waypoints_wgs84(frame),
        eta=[float(x) for x in route.eta],
        eta_early=[float(x) for x in route.eta_early],
        eta_late=[float(x) for x in route.eta_late],
        departure=float(route.departure),
        length_m=float(route.length_m),
        cruise_speed_mps=float(route.cruise_speed_mps),
    )


def route_domain(rec: RouteRecord, frame: LocalFrame) -> Route:
    """A stored route back in the local frame (a domain Route)."""
    xy = np.asarray(rec.waypoints_wgs84, dtype=float)
    x, y = frame.to_local(xy[:, 0], xy[:, 1])
    return Route(
        waypoints=np.column_stack([x, y]),
        eta=np.asarray(rec.eta, dtype=float),
        eta_early=np.asarray(rec.eta_early, dtype=float),
        eta_late=np.asarray(rec.eta_late, dtype=float),
        departure=rec.departure,
        cruise_speed_mps=rec.cruise_speed_mps,
        length_m=rec.length_m,
        expanded=0,
        seconds=0.0,
    )


def ellipses_to_json(ellipses: tuple[Ellipse, ...], frame: LocalFrame) -> list[dict[str, Any]]:
    """Ellipses (local frame) as JSON: WGS84 lon/lat mean, covariance in local m^2 (one projection call)."""
    if not ellipses:
        return []
    means = np.array([e.mean for e in ellipses], dtype=float)
    lon, lat = frame.to_wgs84(means[:, 0], means[:, 1])
    return [
        {
            "t": float(e.t),
            "mean": [float(a), float(b)],
            "cov": [[float(v) for v in row] for row in e.cov],
            "z": float(e.z),
        }
        for e, a, b in zip(ellipses, np.atleast_1d(lon), np.atleast_1d(lat), strict=True)
    ]


def ellipses_from_json(items: list[dict[str, Any]], frame: LocalFrame) -> tuple[Ellipse, ...]:
    if not items:
        return ()
    lonlat = np.array([d["mean"] for d in items], dtype=float)
    x, y = frame.to_local(lonlat[:, 0], lonlat[:, 1])
    out = []
    for d, xi, yi in zip(items, np.atleast_1d(x), np.atleast_1d(y), strict=True):
        c = d["cov"]
        out.append(
            Ellipse(
                t=float(d["t"]),
                mean=(float(xi), float(yi)),
                cov=((float(c[0][0]), float(c[0][1])), (float(c[1][0]), float(c[1][1]))),
                z=float(d["z"]),
            )
        )
    return tuple(out)


def ellipses_of_many(items: Sequence[list[dict[str, Any]]], frame: LocalFrame) -> list[tuple[Ellipse, ...]]:
    """:func:`ellipses_from_json` of many volumes, their means projected in one call (the same floats)."""
    flat = [d for one in items for d in one]
    if not flat:
        return [() for _ in items]
    lonlat = np.array([d["mean"] for d in flat], dtype=float)
    x, y = frame.to_local(lonlat[:, 0], lonlat[:, 1])
    every = [
        Ellipse(
            t=float(d["t"]),
            mean=(float(xi), float(yi)),
            cov=((float(c[0][0]), float(c[0][1])), (float(c[1][0]), float(c[1][1]))),
            z=float(d["z"]),
        )
        for d, xi, yi in zip(flat, np.atleast_1d(x), np.atleast_1d(y), strict=True)
        for c in (d["cov"],)
    ]
    out, k = [], 0
    for one in items:
        out.append(tuple(every[k : k + len(one)]))
        k += len(one)
    return out


def volume_records(
    operation_id: UUID,
    kind: VolumeKind,
    items: Sequence[OperationalVolume | Obstacle4D],
    frame: LocalFrame,
) -> list[VolumeRecord]:
    """Local-frame volumes (OperationalVolume or Obstacle4D: footprint, times, altitudes) as WGS84 records."""
    return [
        VolumeRecord(
            operation_id=operation_id,
            kind=kind,
            ordinal=k,
            footprint=frame.geometry_to_wgs84(v.footprint),
            time_start=float(v.time_start),
            time_end=float(v.time_end),
            altitude_lower_m=float(v.altitude_lower_m),
            altitude_upper_m=float(v.altitude_upper_m),
            ellipses=ellipses_to_json(getattr(v, "ellipses", ()), frame),
        )
        for k, v in enumerate(items)
    ]


def contract_records(operation_id: UUID, contract: Contract, frame: LocalFrame) -> list[VolumeRecord]:
    return volume_records(operation_id, VolumeKind.CONTRACT, contract.ovs, frame)


def operational_volume(
    rec: VolumeRecord,
    frame: LocalFrame,
    with_ellipses: bool = True,
    local_footprint: BaseGeometry | None = None,
) -> OperationalVolume:
    """A stored volume as a local-frame OV (``local_footprint``: its footprint already in the frame)."""
    return OperationalVolume(
        time_start=rec.time_start,
        time_end=rec.time_end,
        footprint=frame.geometry_to_local(rec.footprint) if local_footprint is None else local_footprint,
        altitude_lower_m=rec.altitude_lower_m,
        altitude_upper_m=rec.altitude_upper_m,
        ellipses=ellipses_from_json(rec.ellipses, frame) if with_ellipses else (),
    )


def contract_domain(records: list[VolumeRecord], frame: LocalFrame) -> Contract:
    return Contract(tuple(operational_volume(r, frame) for r in sorted(records, key=lambda r: r.ordinal)))


def reservation_records(
    operation_id: UUID, obstacles: list[Obstacle4D], frame: LocalFrame
) -> list[VolumeRecord]:
    """The planner's reservation obstacles (:class:`Obstacle4D`, local) as WGS84 volume records."""
    return volume_records(operation_id, VolumeKind.RESERVATION, obstacles, frame)


def obstacles(
    owner: str, records: list[VolumeRecord], frame: LocalFrame, local: list[BaseGeometry] | None = None
) -> list[Obstacle4D]:
    """Occupancy obstacles (local frame) of one operation's stored volumes (``local``: their
    footprints already in the frame, in the records' order)."""
    feet = frame.geometries_to_local([r.footprint for r in records]) if local is None else local
    contract = [(r, f) for r, f in zip(records, feet, strict=True) if r.kind is VolumeKind.CONTRACT]
    out: list[Obstacle4D] = []
    if contract:
        contract.sort(key=lambda rf: rf[0].ordinal)
        ellipses = ellipses_of_many([r.ellipses for r, _ in contract], frame)
        ovs = tuple(
            replace(operational_volume(r, frame, with_ellipses=False, local_footprint=f), ellipses=e)
            for (r, f), e in zip(contract, ellipses, strict=True)
        )
        out.extend(obstacles_from_contract(owner, Contract(ovs)))
    for r, foot in zip(records, feet, strict=True):
        if r.kind in (VolumeKind.RESERVATION, VolumeKind.OFF_NOMINAL):
            out.append(
                Obstacle4D(
                    owner=owner,
                    footprint=foot,
                    time_start=r.time_start,
                    time_end=r.time_end,
                    altitude_lower_m=r.altitude_lower_m,
                    altitude_upper_m=r.altitude_upper_m,
                )
            )
    return out


def obstacles_by_owner(
    by_operation: Mapping[UUID, list[VolumeRecord]], frame: LocalFrame
) -> Iterator[tuple[str, list[Obstacle4D]]]:
    """:func:`obstacles` of many operations (owner = the operation id), every footprint converted to
    the local frame in one vectorised call (a start-up rebuild reads tens of thousands)."""
    feet = iter(frame.geometries_to_local([r.footprint for recs in by_operation.values() for r in recs]))
    for op_id, records in by_operation.items():
        yield str(op_id), obstacles(str(op_id), records, frame, [next(feet) for _ in records])


def constraint_nfz(rec: ConstraintRecord, frame: LocalFrame) -> NoFlyZone:
    """A temporary constraint as a time-windowed no-fly zone of the planner."""
    return NoFlyZone(
        id=f"constraint-{rec.id}",
        name=rec.name,
        polygon=frame.geometry_to_local(rec.polygon),
        polygon_wgs84=rec.polygon,
        altitude_lower_m=rec.altitude_lower_m,
        altitude_upper_m=rec.altitude_upper_m,
        time_start=rec.time_start,
        time_end=rec.time_end,
    )


def foreign_obstacles(rec: ForeignIntentRecord, frame: LocalFrame) -> list[Obstacle4D]:
    """A foreign intent's volumes as planner obstacles (local metres), owner ``foreign:<id>``."""
    out = []
    for d in rec.volumes:
        v = Volume4D.from_f3548(d)
        out.append(
            Obstacle4D(
                owner=FOREIGN_PREFIX + str(rec.id),
                footprint=v.footprint_local(frame),
                time_start=v.time_start,
                time_end=v.time_end,
                altitude_lower_m=v.altitude_lower,
                altitude_upper_m=v.altitude_upper,
            )
        )
    return out
