"""Peer subscriptions (ASTM F3548-21): a peer USS's area of interest, which we notify of our intents.

The notifications themselves are written by :mod:`app.services.uss.publishing` when an intent meeting the
area changes. Areas are WGS84 lon/lat, times POSIX seconds, altitudes metres W84.
"""

from __future__ import annotations

import math
import time
from uuid import UUID

from app.domain.volume4d import Volume4D, Volume4DError, f3548_time
from app.services.context import ServiceContext
from app.services.errors import Conflict, InvalidInput, NotFound, NotManager
from app.services.ports import JsonDict
from app.services.records.operations import SubscriptionRecord
from app.services.uss.publishing import clamped, query_references

MAX_SUBSCRIPTION_DAYS = 30.0


def put_subscription(
    ctx: ServiceContext, owner: str, subscription_id: UUID, body: JsonDict, version: int | None = None
) -> JsonDict:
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
    _, _, lo, hi = clamped(area)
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


def delete_subscription(ctx: ServiceContext, owner: str, subscription_id: UUID) -> JsonDict:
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


def subscription_out(rec: SubscriptionRecord) -> JsonDict:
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
