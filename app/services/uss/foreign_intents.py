"""Other USSs' operational intents (ASTM F3548-21): take them in, plan around them, respect priority.

Foreign intents arrive by notification (``POST /uss/v1/operational_intents``), are stored under the
airspace lock with the next change sequence, and become planner obstacles (owner ``foreign:<id>``) in
every process's airspace view (:class:`~app.services.airspace_view.AirspaceView`); the contract
commit re-checks them too (:func:`foreign_conflicts`).

Priority (F3548): an intent may not create a conflict with a higher-priority one; same-priority
conflicts are refused unless ``USS_ALLOW_SAME_PRIORITY_CONFLICTS``. Our planner is stricter still: it
avoids every known intent whatever its priority; the rule decides which conflicts the commit refuses.
"""

from __future__ import annotations

from collections.abc import Iterable
from uuid import UUID

import shapely
from shapely.geometry import Polygon

from app.domain.geo import LocalFrame
from app.domain.volume4d import Volume4D, Volume4DError, from_operational_volume
from app.domain.volumes import Contract
from app.services.context import ServiceContext
from app.services.conversions import FOREIGN_PREFIX, PREFILTER_MARGIN_DEG
from app.services.errors import InvalidInput, NotManager
from app.services.ports import JsonDict, UnitOfWork
from app.services.records.operations import F3548_STATES, ForeignIntentRecord


def may_conflict(new_priority: int, existing_priority: int, allow_same: bool) -> bool:
    """F3548 priority rule: may an intent of ``new_priority`` create a conflict with ``existing_priority``?"""
    if new_priority > existing_priority:
        return True
    return new_priority == existing_priority and allow_same


def receive_notification(ctx: ServiceContext, manager: str, body: JsonDict) -> str:
    """Store, update or delete a foreign intent from a ``PutOperationalIntentDetailsParameters`` body.

    ``manager`` is the notifying USS (its token subject); only it may change the intents it manages.
    Returns what happened: "created", "updated", "deleted", "stale" or "unknown".
    """
    try:
        intent_id = UUID(str(body.get("operational_intent_id")))
    except ValueError:
        raise InvalidInput("operational_intent_id must be a UUID") from None
    oi = body.get("operational_intent")
    with ctx.locked() as uow:
        repo = uow.foreign_intents
        existing = repo.get(intent_id, for_update=True)
        if existing is not None and existing.manager != manager:
            raise NotManager(f"operational intent {intent_id} is managed by another USS")
        if uow.operations.get(intent_id) is not None:
            raise NotManager(f"operational intent {intent_id} is managed by this USS")
        if oi is None:
            if existing is None or existing.deleted:
                return "unknown"
            repo.mark_deleted(intent_id, uow.next_seq())
            return "deleted"
        rec = _foreign_record(intent_id, manager, oi)
        if existing is not None and not existing.deleted and rec.version < existing.version:
            return "stale"
        repo.upsert(rec, uow.next_seq())
        for observer in ctx.foreign_intent_observers:  # SCD0095: our users told of the conflict
            observer(uow, rec)
        return "updated" if existing is not None else "created"


def _parse_volumes(items: Iterable[JsonDict] | None, where: str) -> list[Volume4D]:
    out = []
    for k, d in enumerate(items or []):
        try:
            v = Volume4D.from_f3548(d)
        except Volume4DError as exc:
            raise InvalidInput(f"{where}[{k}]: {exc}") from None
        if not v.is_bounded:
            raise InvalidInput(f"{where}[{k}]: time_start, time_end and both altitudes are required")
        if not v.time_end > v.time_start:
            raise InvalidInput(f"{where}[{k}]: time_end must be after time_start")
        out.append(v)
    return out


def _foreign_record(intent_id: UUID, manager: str, oi: JsonDict) -> ForeignIntentRecord:
    ref, details = oi.get("reference") or {}, oi.get("details") or {}
    if str(ref.get("id")) != str(intent_id):
        raise InvalidInput("operational_intent.reference.id must equal operational_intent_id")
    if not ref.get("ovn"):
        raise InvalidInput("operational_intent.reference.ovn must be populated")
    state = ref.get("state")
    if state not in F3548_STATES:
        raise InvalidInput(f"operational_intent.reference.state must be one of {', '.join(F3548_STATES)}")
    nominal = _parse_volumes(details.get("volumes"), "operational_intent.details.volumes")
    off = _parse_volumes(details.get("off_nominal_volumes"), "operational_intent.details.off_nominal_volumes")
    if state in ("Accepted", "Activated", "Nonconforming") and not nominal:
        raise InvalidInput(f"an operational intent in state {state} needs at least one volume")
    if state in ("Nonconforming", "Contingent") and not off:
        raise InvalidInput(f"an operational intent in state {state} needs off_nominal_volumes")
    vols = nominal + off
    extent = shapely.union_all([v.polygon_wgs84().convex_hull for v in vols]).convex_hull
    if not isinstance(extent, Polygon):
        extent = extent.buffer(PREFILTER_MARGIN_DEG)
    priority = details.get("priority")
    return ForeignIntentRecord(
        id=intent_id,
        manager=manager,
        uss_base_url=str(ref.get("uss_base_url", "")),
        ovn=str(ref["ovn"]),
        version=int(ref.get("version") or 0),
        state=state,
        priority=int(priority) if isinstance(priority, int) else 0,
        time_start=min(v.time_start for v in vols),
        time_end=max(v.time_end for v in vols),
        extent=extent,
        volumes=[v.to_f3548() for v in vols],
    )


def foreign_conflicts(
    uow: UnitOfWork, frame: LocalFrame, contract: Contract, priority: int, allow_same: bool
) -> list[str]:
    """``foreign:<id>`` of the foreign intents our contract would conflict with against the priority rule.

    ``allow_same``: same-priority conflicts are allowed (``USS_ALLOW_SAME_PRIORITY_CONFLICTS``).
    """
    repo = uow.foreign_intents
    found: set[str] = set()
    for ov in contract.ovs:
        ours = from_operational_volume(ov, frame)
        area = frame.geometry_to_wgs84(ov.footprint).buffer(PREFILTER_MARGIN_DEG)
        for rec in repo.overlapping(area, ov.time_start, ov.time_end):
            key = FOREIGN_PREFIX + str(rec.id)
            if key in found or may_conflict(priority, rec.priority, allow_same):
                continue
            if any(ours.intersects(Volume4D.from_f3548(d), frame=frame) for d in rec.volumes):
                found.add(key)
    return sorted(found)
