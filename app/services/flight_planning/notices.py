"""User notifications of the flight_planning interface when a peer's intent meets one of our flights.

F3548 SCD0095: when another USS's operational intent comes to conflict with one of ours, our user is
told. The composition root wires :func:`on_foreign_intent` as a ``ForeignIntentObserver``, which
:func:`app.services.uss.foreign_intents.receive_notification` calls in the same transaction as the stored
intent: every flight plan of ours whose operation the new or updated intent conflicts with
(GEN0500 rule, :func:`app.domain.f3548_rules.volumes_conflict`) gets a notification for its owner,
which ``GET /flight_planning/v1/user_notifications`` serves.
"""

from __future__ import annotations

import time
from uuid import UUID

from app.domain import f3548_rules as rules
from app.domain.volume4d import Volume4D
from app.services.conversions import PREFILTER_MARGIN_DEG
from app.services.flight_planning.checks import as_volume4d
from app.services.ports import UnitOfWork
from app.services.records.airspace import Extent4D
from app.services.records.flight_planning import UserNotificationRecord
from app.services.records.operations import ForeignIntentRecord, VolumeKind, VolumeQuery


def on_foreign_intent(uow: UnitOfWork, rec: ForeignIntentRecord) -> int:
    """Notify the owners of our flight plans that ``rec`` conflicts with; returns how many were told."""
    theirs = [Volume4D.from_f3548(d) for d in rec.volumes]
    if not theirs:
        return 0
    lo = min(v.altitude_lower for v in theirs) - 0.05
    hi = max(v.altitude_upper for v in theirs) + 0.05
    near = Extent4D(rec.extent.buffer(PREFILTER_MARGIN_DEG), rec.time_start, rec.time_end, lo, hi)
    hits = uow.volumes.query_4d(VolumeQuery(near, (VolumeKind.CONTRACT, VolumeKind.OFF_NOMINAL)))
    by_op: dict[UUID, list[Volume4D]] = {}
    for v in hits:
        by_op.setdefault(v.operation_id, []).append(as_volume4d(v))
    conflicting = [op_id for op_id, ours in by_op.items() if rules.any_conflict(ours, theirs)]
    told = 0
    for plan in uow.flight_plans.with_operations(sorted(conflicting, key=str)):
        uow.user_notifications.add(
            plan.owner,
            UserNotificationRecord(
                observed_at=time.time(),
                message=(
                    f"operational intent {rec.id} of {rec.manager} ({rec.state}, priority {rec.priority}) "
                    f"conflicts with flight plan {plan.id}"
                ),
                conflicts="Single",
                flight_plan_id=plan.id,
            ),
        )
        told += 1
    return told
