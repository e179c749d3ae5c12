"""Records -> response bodies (GeoJSON geometry, RFC 3339 times)."""

from __future__ import annotations

import enum
import typing
from typing import Any

from fastapi.responses import JSONResponse
from shapely.geometry import mapping

from app.api.schemas import FlaggedOut, JobLink, LineStringGeo, OperationOut, ReplanOut, WaypointEta, t
from app.services.records.airspace import ConstraintRecord
from app.services.records.operations import Flag, OperationRecord, PendingReplan, VolumeRecord


class GeoJSONResponse(JSONResponse):
    """A GeoJSON document (RFC 7946): JSON under its own media type, which the OpenAPI document states."""

    media_type = "application/geo+json"


def operation_out(op: OperationRecord) -> OperationOut:
    href = f"/operations/{op.id}"
    links = {"self": href}
    job = None
    if op.job_id is not None:
        links["job"] = f"/jobs/{op.job_id}"
        job = JobLink(id=op.job_id, href=links["job"], stage=op.job_stage, progress=op.job_progress)
    contract = None
    if op.state.published:
        contract = links["contract"] = f"{href}/contract"
    route = etas = None
    if op.route is not None:
        r = op.route
        route = LineStringGeo(coordinates=r.waypoints_wgs84)
        etas = [
            WaypointEta(lon=p[0], lat=p[1], eta=t(a), eta_early=t(b), eta_late=t(c))
            for p, a, b, c in zip(r.waypoints_wgs84, r.eta, r.eta_early, r.eta_late, strict=True)
        ]

    def endpoint(ref: str | None, lonlat: tuple[float, float]) -> dict[str, Any]:
        out: dict[str, Any] = {"lon": lonlat[0], "lat": lonlat[1]}
        if ref is not None:
            out["vertiport"] = ref
        return out

    return OperationOut(
        **_same_named(op),
        id=str(op.id),
        origin=endpoint(op.origin_ref, op.origin_lonlat),
        destination=endpoint(op.destination_ref, op.destination_lonlat),
        route=route,
        etas=etas or [],
        length_m=None if op.route is None else op.route.length_m,
        job=job,
        flight_model=op.flight_model,
        contract=contract,
        links=links,
        replan=None if op.replan is None else _replan_out(op.replan),
        flagged=None if op.flagged is None else _flag_out(op.flagged),
    )


def _replan_out(pending: PendingReplan) -> ReplanOut:
    cid = None if pending.constraint_id is None else str(pending.constraint_id)
    return ReplanOut(cause=pending.cause, constraint_id=cid, reason=pending.reason, since=t(pending.at))


def _flag_out(flag: Flag) -> FlaggedOut:
    cid = None if flag.constraint_id is None else str(flag.constraint_id)
    return FlaggedOut(reason=flag.reason, constraint_id=cid, since=t(flag.at))


_DERIVED = frozenset(
    {
        "id",
        "origin",
        "destination",
        "route",
        "etas",
        "length_m",
        "job",
        "flight_model",
        "contract",
        "links",
        "replan",
        "flagged",
    }
)


def _same_named(op: OperationRecord) -> dict[str, Any]:
    """The record's fields that :class:`OperationOut` has under the same name: enums as their values,
    POSIX times (a float into a text field) as RFC 3339."""
    out: dict[str, Any] = {}
    for name, f in OperationOut.model_fields.items():
        if name in _DERIVED:
            continue
        value = getattr(op, name)
        if isinstance(value, enum.Enum):
            value = value.value
        elif isinstance(value, float) and str in (typing.get_args(f.annotation) or (f.annotation,)):
            value = t(value)
        out[name] = value
    return out


def volume_feature(v: VolumeRecord, ellipses: bool = False) -> dict[str, Any]:
    props: dict[str, Any] = {
        "operation_id": str(v.operation_id),
        "kind": v.kind.value,
        "ordinal": v.ordinal,
        "time_start": t(v.time_start),
        "time_end": t(v.time_end),
        "altitude_lower_m": v.altitude_lower_m,
        "altitude_upper_m": v.altitude_upper_m,
    }
    if ellipses:
        props["ellipses"] = [{**e, "t": t(e["t"])} for e in v.ellipses]
    return {"type": "Feature", "id": v.id, "geometry": mapping(v.footprint), "properties": props}


def feature_collection(features: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    return {"type": "FeatureCollection", "features": features, **extra}


def constraint_feature(c: ConstraintRecord) -> dict[str, Any]:
    return {
        "type": "Feature",
        "id": str(c.id),
        "geometry": mapping(c.polygon),
        "properties": {
            "name": c.name,
            "owner": c.owner,
            "time_start": t(c.time_start),
            "time_end": t(c.time_end),
            "altitude_lower_m": c.altitude_lower_m,
            "altitude_upper_m": c.altitude_upper_m,
            "created_at": t(c.created_at),
        },
    }
