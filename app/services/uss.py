"""Use cases of the USS-to-USS side (ASTM F3548-21): publish our intents, take in foreign ones, notify.

* Our Accepted operations are published as F3548 operational intents (``reference`` + ``details`` with
  the contract's OVs as ``Volume4D``s); the OVN is the operation's, changing on every modification.
* Foreign intents arrive by notification (``POST /uss/v1/operational_intents``), are stored under the
  airspace lock with the next change sequence, and become planner obstacles (owner ``foreign:<id>``)
  in every process's airspace view (:func:`sync_foreign`); the contract commit re-checks them too.
* Peer subscriptions (areas of interest) make us write an F3548 notification into the outbox, in the
  same transaction, whenever one of our intents meeting the area is accepted, modified or ended.

Priority (F3548): an intent may not create a conflict with a higher-priority one; same-priority
conflicts are refused unless ``USS_ALLOW_SAME_PRIORITY_CONFLICTS``. Our planner is stricter still: it
avoids every known intent whatever its priority; the rule decides which conflicts the commit refuses.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Iterable
from typing import Any
from uuid import UUID

import shapely
from shapely.geometry import Polygon

from app.domain.geo import LocalFrame
from app.domain.volume4d import (
    Volume4D,
    Volume4DError,
    f3548_time,
    from_operational_volume,
    from_polygon_wgs84,
)
from app.services.errors import Conflict, InvalidInput, NotFound, ServiceError
from app.services.model import OperationRecord, OperationState, VolumeKind, VolumeRecord
from app.services.uss_model import F3548_STATES, ForeignIntentRecord, SubscriptionRecord
from app.settings import UssSettings

log = logging.getLogger(__name__)

FOREIGN_PREFIX = "foreign:"
# F3548 requires reference.subscription_id; without a DSS we have no DSS subscription: a fixed UUID.
NO_DSS_SUBSCRIPTION = "00000000-0000-4000-8000-000000000000"
# Clamps for unbounded query sides (POSIX s, metres W84).
T_MIN, T_MAX = 0.0, 4102444800.0  # 1970 .. 2100
ALT_MIN, ALT_MAX = -8000.0, 100000.0
PREFILTER_MARGIN_DEG = 1e-5  # ~1 m: PostGIS lon/lat prefilters only over-select
MAX_SUBSCRIPTION_DAYS = 30.0


@functools.lru_cache(maxsize=1)
def uss_settings() -> UssSettings:
    """This process's USS settings (read from the environment on first use)."""
    return UssSettings()


class NotManager(ServiceError):
    """The caller is not the USS that manages this entity (the API answers 403)."""

    title = "Forbidden"


def may_conflict(new_priority: int, existing_priority: int, allow_same: bool) -> bool:
    """F3548 priority rule: may an intent of ``new_priority`` create a conflict with ``existing_priority``?"""
    if new_priority > existing_priority:
        return True
    return new_priority == existing_priority and allow_same


# -------------------------------------------------------------------- publishing our intents


def published_volumes(volumes: Iterable[VolumeRecord]) -> list[Volume4D]:
    """The contract OVs of one operation as Volume4Ds (WGS84 footprints, metres W84, POSIX s)."""
    contract = sorted((v for v in volumes if v.kind is VolumeKind.CONTRACT), key=lambda v: v.ordinal)
    return [
        from_polygon_wgs84(v.footprint, v.altitude_lower_m, v.altitude_upper_m, v.time_start, v.time_end)
        for v in contract
    ]


def f3548_state(op: OperationRecord, sub_state: str | None = None) -> str:
    """Our operation's F3548 OperationalIntentState (only Accepted, i.e. published, ones have one).

    ``sub_state`` is the lifecycle state stored for it (Activated, Nonconforming, Contingent); none
    means "Accepted".
    """
    if op.state is OperationState.ACCEPTED:
        return sub_state or "Accepted"
    raise NotFound(f"operational intent {op.id} is not published (state {op.state.value})")


# F3548 lifecycle: Accepted -> Activated; Activated <-> Nonconforming; either -> Contingent; ended by delete.
TRANSITIONS: dict[str, frozenset[str]] = {
    "Accepted": frozenset({"Activated"}),
    "Activated": frozenset({"Nonconforming", "Contingent"}),
    "Nonconforming": frozenset({"Activated", "Contingent"}),
    "Contingent": frozenset(),
}


def intent_reference(
    op: OperationRecord,
    vols: list[Volume4D],
    settings: UssSettings,
    with_ovn: bool = True,
    sub_state: str | None = None,
) -> dict[str, Any]:
    """F3548 ``OperationalIntentReference`` of one of our operations."""
    ref: dict[str, Any] = {
        "id": str(op.id),
        "manager": settings.manager,
        "uss_availability": "Normal",
        "version": int(op.version),
        "state": f3548_state(op, sub_state),
        "time_start": f3548_time(min(v.time_start for v in vols)),
        "time_end": f3548_time(max(v.time_end for v in vols), round_up=True),
        "uss_base_url": settings.base_url.rstrip("/"),
        "subscription_id": NO_DSS_SUBSCRIPTION,
    }
    if with_ovn:
        ref["ovn"] = op.ovn
    return ref


def operational_intent(
    op: OperationRecord, volumes: list[VolumeRecord], settings: UssSettings, sub_state: str | None = None
) -> dict[str, Any]:
    """F3548 ``OperationalIntent`` ({reference, details}) of one of our Accepted operations.

    The contract's OVs are the nominal volumes; Nonconforming also publishes them as off-nominal
    volumes, and Contingent only as off-nominal volumes (F3548: no nominal volumes then).
    """
    vols = published_volumes(volumes)
    if not vols:
        raise NotFound(f"operational intent {op.id} has no contract")
    state = f3548_state(op, sub_state)
    wire = [v.to_f3548() for v in vols]
    return {
        "reference": intent_reference(op, vols, settings, sub_state=sub_state),
        "details": {
            "volumes": [] if state == "Contingent" else wire,
            "off_nominal_volumes": wire if state in ("Nonconforming", "Contingent") else [],
            "priority": int(op.priority),
        },
    }


def get_operational_intent(ctx: Any, intent_id: UUID) -> dict[str, Any]:
    """``GetOperationalIntentDetailsResponse`` of one of our published intents (404 otherwise)."""
    with ctx.uow() as uow:
        op = uow.operations.get(intent_id)
        if op is None:
            raise NotFound(f"operational intent {intent_id} not found")
        f3548_state(op)
        vols = uow.volumes.of(intent_id, VolumeKind.CONTRACT)
        sub_state = uow.intent_states.get(intent_id)
    return {"operational_intent": operational_intent(op, vols, ctx.settings.uss, sub_state)}


def _clamped(v: Volume4D) -> tuple[float, float, float, float]:
    t0 = T_MIN if not math.isfinite(v.time_start) else max(v.time_start, T_MIN)
    t1 = T_MAX if not math.isfinite(v.time_end) else min(v.time_end, T_MAX)
    lo = ALT_MIN if not math.isfinite(v.altitude_lower) else max(v.altitude_lower, ALT_MIN)
    hi = ALT_MAX if not math.isfinite(v.altitude_upper) else min(v.altitude_upper, ALT_MAX)
    return t0, t1, lo, hi


def query_references(ctx: Any, area: Volume4D) -> dict[str, Any]:
    """``QueryOperationalIntentReferenceResponse``: our published intents meeting the 4D area.

    As from a DSS, the references carry no OVN (a peer gets it with the details).
    """
    t0, t1, lo, hi = _clamped(area)
    settings = ctx.settings.uss
    with ctx.uow() as uow:
        hits = uow.volumes.query_4d(
            area.polygon_wgs84().buffer(PREFILTER_MARGIN_DEG),
            t0,
            t1,
            lo,
            hi,
            kinds=[VolumeKind.CONTRACT],
            limit=100_000,
        )
        ids = sorted({v.operation_id for v in hits}, key=str)
        refs = []
        by_op = uow.volumes.for_operations(ids)
        states = uow.intent_states.many(ids)
        for op_id in ids:
            op = uow.operations.get(op_id)
            if op is None or op.state is not OperationState.ACCEPTED:
                continue
            vols = published_volumes(by_op.get(op_id, []))
            if any(area.intersects(v) for v in vols):
                refs.append(intent_reference(op, vols, settings, with_ovn=False, sub_state=states.get(op_id)))
    return {"operational_intent_references": refs}


# -------------------------------------------------------------------- foreign intents


def _parse_volumes(items: Iterable[Any], where: str) -> list[Volume4D]:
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


def receive_notification(ctx: Any, manager: str, body: dict[str, Any]) -> str:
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
        return "updated" if existing is not None else "created"


def _foreign_record(intent_id: UUID, manager: str, oi: dict[str, Any]) -> ForeignIntentRecord:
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


def foreign_obstacles(rec: ForeignIntentRecord, frame: LocalFrame) -> list[Any]:
    """A foreign intent's volumes as planner obstacles (local metres), owner ``foreign:<id>``."""
    from app.domain.occupancy import Obstacle4D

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


def sync_foreign(uow: Any, index: Any, frame: LocalFrame, since_seq: int | None) -> None:
    """Bring the occupancy index's foreign obstacles up to date (all of them when ``since_seq`` is None)."""
    repo = uow.foreign_intents
    records = repo.live() if since_seq is None or since_seq < 0 else repo.changed_since(since_seq)
    for rec in records:
        owner = FOREIGN_PREFIX + str(rec.id)
        if rec.deleted:
            index.remove(owner)
        else:
            index.add(owner, foreign_obstacles(rec, frame))


def foreign_conflicts(uow: Any, frame: LocalFrame, contract: Any, priority: int) -> list[str]:
    """``foreign:<id>`` of the foreign intents our contract would conflict with against the priority rule."""
    allow_same = uss_settings().allow_same_priority_conflicts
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


# -------------------------------------------------------------------- subscriptions and notifications


def put_subscription(
    ctx: Any, owner: str, subscription_id: UUID, body: dict[str, Any], version: int | None = None
) -> dict[str, Any]:
    """Create or replace a peer's subscription; returns a ``PutSubscriptionResponse``-shaped dict."""
    try:
        area = Volume4D.from_f3548(body.get("extents"))
    except Volume4DError as exc:
        raise InvalidInput(f"extents: {exc}") from None
    now = time.time()
    t0 = area.time_start if math.isfinite(area.time_start) else now
    t1 = area.time_end if math.isfinite(area.time_end) else t0 + 86400.0
    if not t1 > t0:
        raise InvalidInput("extents.time_end must be after extents.time_start")
    if t1 <= now:
        raise InvalidInput("extents.time_end is in the past")
    if t1 - t0 > MAX_SUBSCRIPTION_DAYS * 86400.0:
        raise InvalidInput(f"a subscription may last at most {MAX_SUBSCRIPTION_DAYS:g} days")
    _, _, lo, hi = _clamped(area)
    base_url = str(body.get("uss_base_url", "")).rstrip("/")
    if not base_url.startswith(("http://", "https://")):
        raise InvalidInput("uss_base_url must be an http(s) URL")
    notify = bool(body.get("notify_for_operational_intents", True))
    with ctx.uow() as uow:
        repo = uow.subscriptions
        existing = repo.get(subscription_id, for_update=True)
        if existing is not None and existing.owner != owner:
            raise NotManager(f"subscription {subscription_id} belongs to another USS")
        if version is not None and (existing is None or existing.version != version):
            raise Conflict(f"subscription {subscription_id}: version {version} is not the current one")
        rec = SubscriptionRecord(
            id=subscription_id,
            owner=owner,
            uss_base_url=base_url,
            extents=dict(body.get("extents") or {}),
            area=area.polygon_wgs84(),
            time_start=t0,
            time_end=t1,
            altitude_lower_m=lo,
            altitude_upper_m=hi,
            notify_for_operational_intents=notify,
            notification_index=existing.notification_index if existing else 0,
            version=(existing.version + 1) if existing else 1,
        )
        repo.save(rec)
    refs = query_references(ctx, Volume4D(area.outline, lo, hi, t0, t1))["operational_intent_references"]
    return {"subscription": subscription_out(rec), "operational_intent_references": refs}


def delete_subscription(ctx: Any, owner: str, subscription_id: UUID) -> dict[str, Any]:
    """Delete a peer's subscription; returns a ``DeleteSubscriptionResponse``-shaped dict."""
    with ctx.uow() as uow:
        repo = uow.subscriptions
        existing = repo.get(subscription_id, for_update=True)
        if existing is None:
            raise NotFound(f"subscription {subscription_id} not found")
        if existing.owner != owner:
            raise NotManager(f"subscription {subscription_id} belongs to another USS")
        repo.delete(subscription_id)
    return {"subscription": subscription_out(existing)}


def subscription_out(rec: SubscriptionRecord) -> dict[str, Any]:
    """F3548 ``Subscription`` shape."""
    return {
        "id": str(rec.id),
        "version": str(rec.version),
        "notification_index": rec.notification_index,
        "time_start": f3548_time(rec.time_start),
        "time_end": f3548_time(rec.time_end, round_up=True),
        "uss_base_url": rec.uss_base_url,
        "notify_for_operational_intents": rec.notify_for_operational_intents,
        "notify_for_constraints": False,
        "implicit_subscription": False,
        "dependent_operational_intents": [],
    }


def _subscribers(uow: Any, volumes: list[VolumeRecord]) -> dict[str, list[SubscriptionRecord]]:
    repo = uow.subscriptions
    by_peer: dict[str, dict[UUID, SubscriptionRecord]] = {}
    for v in volumes:
        if v.kind is not VolumeKind.CONTRACT:
            continue
        for s in repo.matching(v.footprint, v.time_start, v.time_end, v.altitude_lower_m, v.altitude_upper_m):
            by_peer.setdefault(s.uss_base_url, {})[s.id] = s
    return {peer: list(subs.values()) for peer, subs in by_peer.items()}


def _enqueue(uow: Any, op_id: UUID, subscribers: dict[str, list[SubscriptionRecord]], oi: Any) -> int:
    repo = uow.subscriptions
    writer = uow.outbox
    n = 0
    for peer, subs in subscribers.items():
        states = [
            (str(s.id), repo.next_notification_index(s.id)) for s in sorted(subs, key=lambda s: str(s.id))
        ]
        writer.add(subs[0].id, peer, op_id, notification_payload(str(op_id), oi, states))
        n += 1
    return n


def on_operation_published(
    uow: Any, op: OperationRecord, volumes: list[VolumeRecord], sub_state: str | None = None
) -> int:
    """Our operation was accepted or modified: notify subscribers whose area it meets (same transaction)."""
    subscribers = _subscribers(uow, volumes)
    if not subscribers:
        return 0
    return _enqueue(uow, op.id, subscribers, operational_intent(op, volumes, uss_settings(), sub_state))


def change_state(
    ctx: Any, operation_id: UUID, owner: str, new_state: str, ovn: str
) -> tuple[OperationRecord, str]:
    """Move one of our Accepted operations along the F3548 lifecycle; the OVN and version change.

    404 unknown (or not the owner's), 409 not Accepted, stale ``ovn`` or a transition F3548 forbids.
    Subscribers are notified in the same transaction.
    """
    from dataclasses import replace

    from app.services.lifecycle import new_ovn  # (lifecycle imports this module)

    if new_state not in TRANSITIONS:
        raise InvalidInput(f"state must be one of {', '.join(TRANSITIONS)}")
    with ctx.locked() as uow:
        op = uow.operations.get(operation_id, for_update=True)
        if op is None or op.owner != owner:
            raise NotFound(f"operation {operation_id} not found")
        if op.state is not OperationState.ACCEPTED:
            raise Conflict(
                f"operation {operation_id} is {op.state.value}: only an Accepted one has an F3548 state"
            )
        if ovn != op.ovn:
            raise Conflict(f"operation {operation_id}: OVN {ovn!r} is stale (it changed since)")
        current = uow.intent_states.get(operation_id) or "Accepted"
        if new_state not in TRANSITIONS[current]:
            raise Conflict(f"F3548 does not allow {current} -> {new_state} (end an intent with DELETE)")
        seq = uow.next_seq()
        changed = replace(op, ovn=new_ovn(), version=op.version + 1, updated_at=time.time(), seq=seq)
        uow.operations.save(changed)
        uow.intent_states.set(operation_id, new_state)
        on_operation_published(uow, changed, uow.volumes.of(operation_id, VolumeKind.CONTRACT), new_state)
        return changed, new_state


def on_operation_ending(uow: Any, op: OperationRecord) -> int:
    """Our operation is about to end (its volumes still stored): notify the deletion to subscribers."""
    if op.state is not OperationState.ACCEPTED:
        return 0  # never published
    subscribers = _subscribers(uow, uow.volumes.of(op.id, VolumeKind.CONTRACT))
    if not subscribers:
        return 0
    return _enqueue(uow, op.id, subscribers, None)


def notification_payload(
    operational_intent_id: str,
    operational_intent: dict[str, Any] | None,
    subscriptions: list[tuple[str, int]],
) -> dict[str, Any]:
    """A ``PutOperationalIntentDetailsParameters`` dict; ``operational_intent`` None means deleted."""
    body: dict[str, Any] = {
        "operational_intent_id": operational_intent_id,
        "subscriptions": [{"subscription_id": s, "notification_index": int(i)} for s, i in subscriptions],
    }
    if operational_intent is not None:
        body["operational_intent"] = dict(operational_intent)
    return body
