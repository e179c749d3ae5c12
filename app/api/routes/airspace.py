"""/airspace, /volumes, /constraints, /jobs."""

from __future__ import annotations

import math
from typing import Any
from uuid import UUID

from fastapi import APIRouter, Body, Path, Query, Response
from shapely.geometry import Polygon, box, shape

from app.api.deps import Ctx
from app.api.errors import PROBLEM_RESPONSES
from app.api.limits import LimitError, check_vertex_count
from app.api.render import GeoJSONResponse, constraint_feature, feature_collection, volume_feature
from app.api.schemas import AirspaceOut, ConstraintIn, JobOut, t
from app.services.airspace import constraints as uc
from app.services.airspace.changes import affected_out
from app.services.airspace.importing import current_airspace, import_and_propagate
from app.services.context import ServiceContext
from app.services.errors import InvalidInput
from app.services.operations.queries import get_job, query_volumes
from app.services.records.airspace import Extent4D
from app.services.records.operations import VolumeKind, VolumeQuery

router = APIRouter(responses=PROBLEM_RESPONSES)


@router.put(
    "/airspace",
    response_model=AirspaceOut,
    tags=["airspace"],
    summary="Import a scenario GeoJSON; every validation problem is reported",
)
def put_airspace(
    ctx: Ctx,
    doc: dict[str, Any] = Body(..., description="scenario GeoJSON FeatureCollection"),
) -> Any:
    airspace_id, airspace, affected = import_and_propagate(ctx, doc)
    _, _, imported = current_airspace(ctx)
    return AirspaceOut(
        id=airspace_id,
        name=airspace.name,
        vertiports=sorted(airspace.vertiports),
        nfzs=len(airspace.nfzs),
        imported_at=t(imported),
        affected_operations=affected_out(affected),
    )


@router.get(
    "/airspace",
    tags=["airspace"],
    summary="The scenario GeoJSON in force",
    response_class=GeoJSONResponse,
)
def get_airspace(ctx: Ctx) -> Any:
    airspace_id, doc, imported = current_airspace(ctx)
    return GeoJSONResponse({**doc, "airspace_id": airspace_id, "imported_at": t(imported)})


def _floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise InvalidInput("invalid volume query", [f"{what} must be comma-separated numbers"]) from None
    if not all(math.isfinite(v) for v in vals):
        raise InvalidInput("invalid volume query", [f"{what} must be finite numbers"])
    return vals


def _area(bbox: str | None, polygon: str | None, max_vertices: int) -> Polygon:
    if (bbox is None) == (polygon is None):
        raise InvalidInput("invalid volume query", ["give exactly one of bbox or polygon"])
    if bbox is not None:
        v = _floats(bbox, "bbox")
        if len(v) != 4 or not (v[0] < v[2] and v[1] < v[3]):
            raise InvalidInput("invalid volume query", ["bbox must be min_lon,min_lat,max_lon,max_lat"])
        area = box(*v)
    else:
        v = _floats(polygon or "", "polygon")
        if len(v) % 2 or len(v) < 6:
            raise InvalidInput("invalid volume query", ["polygon must be lon,lat pairs (at least 3)"])
        try:
            check_vertex_count(len(v) // 2, max_vertices, "polygon")
        except LimitError as exc:
            raise InvalidInput("invalid volume query", [str(exc)]) from None
        area = Polygon(list(zip(v[0::2], v[1::2], strict=True)))
    minx, miny, maxx, maxy = area.bounds
    if minx < -180 or maxx > 180 or miny < -90 or maxy > 90:
        raise InvalidInput("invalid volume query", ["coordinates out of lon/lat range"])
    return area


@router.get(
    "/volumes",
    tags=["volumes"],
    response_class=GeoJSONResponse,
    summary="4D query: everyone's volumes intersecting an area, time range and altitude band",
)
def get_volumes(
    ctx: Ctx,
    bbox: str | None = Query(None, description="min_lon,min_lat,max_lon,max_lat (WGS84)"),
    polygon: str | None = Query(None, description="lon,lat,lon,lat,... (WGS84, at least 3 vertices)"),
    time_start: Any = Query(None, description="RFC 3339; default: unbounded"),
    time_end: Any = Query(None, description="RFC 3339; default: unbounded"),
    altitude_lower_m: float = Query(-1e6),
    altitude_upper_m: float = Query(1e6),
    kind: VolumeKind | None = Query(None, description="contract or reservation; default both"),
    ellipses: bool = Query(False, description="include the ellipse data"),
    limit: int = Query(1000, ge=1, le=10_000),
) -> Any:
    from app.domain.airspace import parse_time

    try:
        t0 = -62135596800.0 if time_start is None else parse_time(time_start)
        t1 = 253402300799.0 if time_end is None else parse_time(time_end)
    except ValueError as exc:
        raise InvalidInput("invalid volume query", [f"time: {exc}"]) from None
    area = _area(bbox, polygon, ctx.settings.limits.max_vertices)
    extent = Extent4D(area, t0, t1, altitude_lower_m, altitude_upper_m)
    q = VolumeQuery(extent, kinds=(kind,) if kind else tuple(VolumeKind), limit=limit)
    vols = query_volumes(ctx, q)
    return GeoJSONResponse(feature_collection([volume_feature(v, ellipses) for v in vols]))


@router.post(
    "/constraints",
    status_code=201,
    tags=["constraints"],
    response_class=GeoJSONResponse,
    summary="Add a temporary NFZ with a time window; lists the operations it meets (re-planned or flagged, "
    "not waited for)",
)
def post_constraint(body: ConstraintIn, response: Response, ctx: Ctx) -> Any:
    rec, affected = uc.add_constraint_and_propagate(ctx, body.name, _constraint_extent(body, ctx), body.owner)
    feature = constraint_feature(rec)
    feature["properties"]["affected_operations"] = affected_out(affected)
    return GeoJSONResponse(feature, status_code=201, headers={"Location": f"/constraints/{rec.id}"})


def _constraint_extent(body: ConstraintIn, ctx: ServiceContext) -> Extent4D:
    """Where and when ``body`` asks the constraint to hold (422 for a malformed or too large polygon)."""
    try:
        poly = shape(body.geometry.model_dump())
    except Exception as exc:  # shapely raises several types for malformed rings
        raise InvalidInput("invalid constraint", [f"geometry: {exc}"]) from None
    try:
        vertices = sum(len(r.coords) - 1 for r in (poly.exterior, *poly.interiors))
        check_vertex_count(vertices, ctx.settings.limits.max_vertices, "geometry")
    except LimitError as exc:
        raise InvalidInput("invalid constraint", [str(exc)]) from None
    t0, t1 = body.time_start.timestamp(), body.time_end.timestamp()
    return Extent4D(poly, t0, t1, body.altitude_lower_m, body.altitude_upper_m)


@router.put(
    "/constraints/{constraint_id}",
    tags=["constraints"],
    response_class=GeoJSONResponse,
    summary="Change a constraint in place; the operations its new extent meets are re-planned or flagged",
)
def put_constraint(constraint_id: UUID, body: ConstraintIn, ctx: Ctx) -> Any:
    rec, affected = uc.change_constraint(ctx, constraint_id, body.name, _constraint_extent(body, ctx))
    feature = constraint_feature(rec)
    feature["properties"]["affected_operations"] = affected_out(affected)
    return GeoJSONResponse(feature)


@router.get(
    "/constraints",
    tags=["constraints"],
    response_class=GeoJSONResponse,
    summary="Active constraints",
)
def get_constraints(ctx: Ctx) -> Any:
    feats = [constraint_feature(r) for r in uc.list_constraints(ctx)]
    return GeoJSONResponse(feature_collection(feats))


@router.get(
    "/constraints/{constraint_id}",
    tags=["constraints"],
    response_class=GeoJSONResponse,
)
def get_constraint(constraint_id: UUID, ctx: Ctx) -> Any:
    return GeoJSONResponse(constraint_feature(uc.get_constraint(ctx, constraint_id)))


@router.delete("/constraints/{constraint_id}", status_code=204, tags=["constraints"])
def delete_constraint(constraint_id: UUID, ctx: Ctx) -> Response:
    uc.delete_constraint(ctx, constraint_id)
    return Response(status_code=204)


@router.get(
    "/jobs/{job_id}",
    response_model=JobOut,
    tags=["jobs"],
    summary="A contract job: state, stage and progress",
)
def get_job_route(ctx: Ctx, job_id: int = Path(ge=1, le=2**63 - 1)) -> Any:
    job = get_job(ctx, job_id)
    return JobOut(
        id=job.id,
        state=job.status,
        stage=job.stage,
        progress=job.progress,
        attempts=job.attempts,
        operation=None if job.operation_id is None else f"/operations/{job.operation_id}",
        operation_state=None if job.operation_state is None else job.operation_state.value,
    )
