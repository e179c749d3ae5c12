"""Publishing our intents (ASTM F3548-21): their wire shape, the reads peers make, notifications.

* Our Accepted and flying operations are published as F3548 operational intents (``reference`` +
  ``details`` with the contract's OVs as ``Volume4D``s); the OVN is the operation's, changing on every
  modification. The intent's state is the operation's (Accepted, Activated, Nonconforming,
  Contingent); Nonconforming and Contingent ones also publish their off-nominal volumes.
* Peer subscriptions (areas of interest, :mod:`app.services.uss.subscriptions`) make us write an F3548
  notification into the outbox, in the same transaction, whenever one of our intents meeting the area
  is accepted, modified or ended (:func:`on_operation_published`, :func:`on_operation_ending`, called by
  :mod:`app.services.operations.lifecycle`). The worker delivers the outbox.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from uuid import UUID

from app.domain.volume4d import Volume4D, f3548_time, from_polygon_wgs84
from app.services.context import ServiceContext
from app.services.conversions import PREFILTER_MARGIN_DEG
from app.services.errors import NotFound
from app.services.ports import JsonDict, UnitOfWork
from app.services.records.airspace import Extent4D
from app.services.records.operations import (
    OperationRecord,
    SubscriptionRecord,
    VolumeKind,
    VolumeQuery,
    VolumeRecord,
)
from app.settings import UssSettings

# F3548 requires reference.subscription_id; without a DSS we have no DSS subscription: a fixed UUID.
NO_DSS_SUBSCRIPTION = "00000000-0000-4000-8000-000000000000"
# Clamps for unbounded query sides (POSIX s, metres W84).
T_MIN, T_MAX = 0.0, 4102444800.0  # 1970 .. 2100
ALT_MIN, ALT_MAX = -8000.0, 100000.0


def clamped(v: Volume4D) -> tuple[float, float, float, float]:
    """(t0, t1, lower, upper) of a 4D area with unbounded sides clamped (POSIX s, metres W84)."""
    t0 = T_MIN if not math.isfinite(v.time_start) else max(v.time_start, T_MIN)
    t1 = T_MAX if not math.isfinite(v.time_end) else min(v.time_end, T_MAX)
    lo = ALT_MIN if not math.isfinite(v.altitude_lower) else max(v.altitude_lower, ALT_MIN)
    hi = ALT_MAX if not math.isfinite(v.altitude_upper) else min(v.altitude_upper, ALT_MAX)
    return t0, t1, lo, hi


def operations_near(uow: UnitOfWork, area: Volume4D, kinds: Sequence[VolumeKind]) -> list[UUID]:
    """Ids (sorted) of the operations with a stored volume of ``kinds`` meeting the 4D ``area`` widened
    by ``PREFILTER_MARGIN_DEG`` (a prefilter: the caller checks the exact intersection if it needs it)."""
    t0, t1, lo, hi = clamped(area)
    widened = Extent4D(area.polygon_wgs84().buffer(PREFILTER_MARGIN_DEG), t0, t1, lo, hi)
    hits = uow.volumes.query_4d(VolumeQuery(widened, tuple(kinds), limit=100_000))
    return sorted({v.operation_id for v in hits}, key=str)


def published_volumes(
    volumes: Iterable[VolumeRecord], kind: VolumeKind = VolumeKind.CONTRACT
) -> list[Volume4D]:
    """One operation's volumes of ``kind`` (the contract OVs by default) as Volume4Ds (WGS84 footprints,
    metres W84, POSIX s)."""
    chosen = sorted((v for v in volumes if v.kind is kind), key=lambda v: (v.ordinal, v.time_start))
    return [
        from_polygon_wgs84(v.footprint, v.altitude_lower_m, v.altitude_upper_m, v.time_start, v.time_end)
        for v in chosen
    ]


def f3548_state(op: OperationRecord) -> str:
    """Our operation's F3548 OperationalIntentState: its own state, while it is published."""
    if op.state.published:
        return op.state.value
    raise NotFound(f"operational intent {op.id} is not published (state {op.state.value})")


def intent_reference(
    op: OperationRecord,
    vols: list[Volume4D],
    settings: UssSettings,
    with_ovn: bool = True,
) -> JsonDict:
    """F3548 ``OperationalIntentReference`` of one of our operations."""
    ref: JsonDict = {
        "id": str(op.id),
        "manager": settings.manager,
        "uss_availability": "Normal",
        "version": int(op.version),
        "state": f3548_state(op),
        "time_start": f3548_time(min(v.time_start for v in vols)),
        "time_end": f3548_time(max(v.time_end for v in vols), round_up=True),
        "uss_base_url": settings.base_url.rstrip("/"),
        "subscription_id": NO_DSS_SUBSCRIPTION,
    }
    if with_ovn:
        ref["ovn"] = op.ovn
    return ref


def operational_intent(op: OperationRecord, volumes: list[VolumeRecord], settings: UssSettings) -> JsonDict:
    """F3548 ``OperationalIntent`` ({reference, details}) of one of our published operations.

    The contract's OVs are the nominal volumes. Nonconforming publishes them and its off-nominal
    volumes (:mod:`app.services.flight.off_nominal`); Contingent only the off-nominal volumes (F3548: no
    nominal volumes then). Declared off-nominal without any (``PUT .../f3548_state``), the contract's
    OVs stand in for them.
    """
    vols = published_volumes(volumes)
    if not vols:
        raise NotFound(f"operational intent {op.id} has no contract")
    state = f3548_state(op)
    off_nominal = state in ("Nonconforming", "Contingent")
    off = published_volumes(volumes, VolumeKind.OFF_NOMINAL) if off_nominal else []
    if off_nominal and not off:
        off = vols
    nominal = [] if state == "Contingent" else vols
    return {
        "reference": intent_reference(op, nominal + off, settings),
        "details": {
            "volumes": [v.to_f3548() for v in nominal],
            "off_nominal_volumes": [v.to_f3548() for v in off],
            "priority": int(op.priority),
        },
    }


def get_operational_intent(ctx: ServiceContext, intent_id: UUID) -> JsonDict:
    """``GetOperationalIntentDetailsResponse`` of one of our published intents (404 otherwise)."""
    with ctx.uow() as uow:
        op = uow.operations.get(intent_id)
        if op is None:
            raise NotFound(f"operational intent {intent_id} not found")
        f3548_state(op)
        vols = uow.volumes.of(intent_id)
    return {"operational_intent": operational_intent(op, vols, ctx.settings.uss)}


def query_references(ctx: ServiceContext, area: Volume4D) -> JsonDict:
    """``QueryOperationalIntentReferenceResponse``: our published intents meeting the 4D area.

    As from a DSS, the references carry no OVN (a peer gets it with the details).
    """
    settings = ctx.settings.uss
    with ctx.uow() as uow:
        ids = operations_near(uow, area, [VolumeKind.CONTRACT, VolumeKind.OFF_NOMINAL])
        refs = []
        by_op = uow.volumes.for_operations(ids)
        for op_id in ids:
            op = uow.operations.get(op_id)
            if op is None or not op.state.published:
                continue
            stored = by_op.get(op_id, [])
            vols = published_volumes(stored) + published_volumes(stored, VolumeKind.OFF_NOMINAL)
            if vols and any(area.intersects(v) for v in vols):
                refs.append(intent_reference(op, vols, settings, with_ovn=False))
    return {"operational_intent_references": refs}


# -------------------------------------------------------------------- notifications (same transaction)


def on_operation_published(
    uow: UnitOfWork,
    op: OperationRecord,
    volumes: list[VolumeRecord],
    settings: UssSettings,
) -> int:
    """Our operation was accepted, modified or changed state: notify subscribers whose area it meets."""
    subscribers = _subscribers(uow, volumes)
    if not subscribers:
        return 0
    return _enqueue(uow, op.id, subscribers, operational_intent(op, volumes, settings))


def on_operation_ending(uow: UnitOfWork, op: OperationRecord) -> int:
    """Our operation is about to end (its volumes still stored): notify the deletion to subscribers."""
    if not op.state.published:
        return 0  # never published
    subscribers = _subscribers(uow, uow.volumes.of(op.id))
    if not subscribers:
        return 0
    return _enqueue(uow, op.id, subscribers, None)


def notification_payload(
    operational_intent_id: str,
    operational_intent: JsonDict | None,
    subscriptions: list[tuple[str, int]],
) -> JsonDict:
    """A ``PutOperationalIntentDetailsParameters`` dict; ``operational_intent`` None means deleted."""
    body: JsonDict = {
        "operational_intent_id": operational_intent_id,
        "subscriptions": [{"subscription_id": s, "notification_index": int(i)} for s, i in subscriptions],
    }
    if operational_intent is not None:
        body["operational_intent"] = dict(operational_intent)
    return body


def _subscribers(uow: UnitOfWork, volumes: list[VolumeRecord]) -> dict[str, list[SubscriptionRecord]]:
    published = [v for v in volumes if v.kind is not VolumeKind.RESERVATION]
    by_peer: dict[str, list[SubscriptionRecord]] = {}
    for s in uow.subscriptions.matching(published):
        by_peer.setdefault(s.uss_base_url, []).append(s)
    return by_peer


def _enqueue(
    uow: UnitOfWork, op_id: UUID, subscribers: dict[str, list[SubscriptionRecord]], oi: JsonDict | None
) -> int:
    repo = uow.subscriptions
    n = 0
    for peer, subs in subscribers.items():
        states = [
            (str(s.id), repo.next_notification_index(s.id)) for s in sorted(subs, key=lambda s: str(s.id))
        ]
        uow.outbox.add(subs[0].id, peer, op_id, notification_payload(str(op_id), oi, states))
        n += 1
    return n
