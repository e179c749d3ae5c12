"""The janitor's gap monitor: flights that stopped reporting.

An Activated flight with no report for ``CONFORMANCE_MAX_GAP_S`` (counted from its activation when it
never reported, and never from before its departure: on the pad silence is no gap) becomes
Nonconforming; a Nonconforming one still silent becomes Contingent after
``CONFORMANCE_CONTINGENT_AFTER_S``; while it stays silent, its off-nominal volume is renewed before
it runs out. The off-nominal volume starts now at the last reported position
(or the nominal one when there is none), grown by the distance flown at speed during the silence.
"""

from __future__ import annotations

import time

import numpy as np

from app.domain.flight.conformance import Schedule, gap_violation
from app.domain.flight.states import FlightState, next_state, reason_for
from app.services.context import ServiceContext
from app.services.flight import off_nominal
from app.services.flight.promise import operation_frame
from app.services.flight.telemetry import monitor_settings
from app.services.ports import UnitOfWork
from app.services.records.operations import OperationRecord, OperationState, VolumeKind

SILENT_STATES = (OperationState.ACTIVATED, OperationState.NONCONFORMING, OperationState.CONTINGENT)


def check_silent(ctx: ServiceContext, now: float | None = None) -> int:
    """Flights silent for longer than CONFORMANCE_MAX_GAP_S: Activated -> Nonconforming, and
    Nonconforming -> Contingent after CONFORMANCE_CONTINGENT_AFTER_S; a silent off-nominal flight's
    off-nominal volume is renewed (grown by the silence) before it runs out. Returns the changes made."""
    now = time.time() if now is None else now
    settings = ctx.settings.conformance
    mon = monitor_settings(settings)
    with ctx.uow() as uow:
        ids = uow.flight.silent([s.value for s in SILENT_STATES], now - settings.max_gap_s)  # pad: dep
    changed = 0
    for op_id in ids:
        with ctx.locked() as uow:
            op = uow.operations.get(op_id, for_update=True)
            if op is None or op.state not in SILENT_STATES:
                continue
            status = uow.flight.get(op_id)
            assert status is not None
            v = gap_violation(
                status.last_report_at, status.activated_at or now, now, settings.max_gap_s, op.departure
            )
            if v is None:
                continue
            tr = next_state(
                FlightState(op.state.value), status.nonconforming_since, False, now, mon.contingent_after_s
            )
            if not tr.changed and not _running_out(uow, op, now, mon.off_nominal_horizon_s):
                continue
            last = (
                _nominal_last(uow, op, now) if status.last_report_at is None else _stored_last(uow, op, now)
            )
            if tr.state.value != op.state.value:
                ctx.metrics.conformance_transition(op.state.value, tr.state.value)
            off_nominal.flight_state_change(
                uow,
                op,
                tr.state,
                reason=reason_for(tr, [v], mon.contingent_after_s) if tr.changed else v.detail,
                violations=[v],
                last=last,
                settings=mon,
                uss=ctx.settings.uss,
                nonconforming_since=tr.nonconforming_since,
            )
            changed += 1
    return changed


def _running_out(uow: UnitOfWork, op: OperationRecord, now: float, horizon_s: float) -> bool:
    """An off-nominal flight whose off-nominal volume covers less than half a horizon from now."""
    if op.state is OperationState.ACTIVATED:
        return False
    current = uow.volumes.of(op.id, VolumeKind.OFF_NOMINAL)
    return not current or max(v.time_end for v in current) < now + horizon_s / 2.0


def _stored_last(uow: UnitOfWork, op: OperationRecord, now: float) -> dict[str, float]:
    rec = uow.telemetry.latest(op.id)
    assert rec is not None and op.route is not None
    frame = operation_frame(op)
    x, y = frame.point_to_local(rec.lon, rec.lat)
    # the aircraft may have flown on since its last report: the volume starts now, grown by the silence
    silence = max(now - rec.time, 0.0)
    speed = max(rec.ground_speed_mps or 0.0, op.cruise_speed_mps)
    return {
        "t": now,
        "x": x,
        "y": y,
        "alt": rec.altitude_m,
        "gs": speed,
        "acc_h": (rec.accuracy_h_m or 0.0) + speed * silence,
        "acc_v": rec.accuracy_v_m or 0.0,
    }


def _nominal_last(uow: UnitOfWork, op: OperationRecord, now: float) -> dict[str, float]:
    """No report ever: the nominal position now, with the whole schedule tolerance as its accuracy."""
    assert op.route is not None
    frame = operation_frame(op)
    wp = np.asarray(op.route.waypoints_wgs84, dtype=float)
    x, y = frame.to_local(wp[:, 0], wp[:, 1])
    s = Schedule(np.column_stack([x, y]), np.asarray(op.route.eta, dtype=float))
    px, py = s.point_at(float(s.nominal_progress(now)))
    silence = max(now - (op.departure or now), 0.0)
    return {
        "t": now,
        "x": px,
        "y": py,
        "alt": (op.altitude_lower_m + op.altitude_upper_m) / 2.0,
        "gs": op.cruise_speed_mps,
        "acc_h": 100.0 + op.cruise_speed_mps * min(silence, 60.0),
        "acc_v": (op.altitude_upper_m - op.altitude_lower_m) / 2.0,
    }
