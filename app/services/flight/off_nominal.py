"""The conformance monitor's decisions applied: Activated, Nonconforming or Contingent, and the
off-nominal volumes that go with them (F3548).

Off-nominal volume rule (:func:`app.domain.flight.off_nominal.off_nominal_volume`): from the newest report at
time t, position p, speed v = max(reported ground speed, cruise speed), accuracies a_h / a_v, over the
horizon H = ``CONFORMANCE_OFF_NOMINAL_HORIZON_S``: the disc of radius v H + a_h +
``CONFORMANCE_OFF_NOMINAL_MARGIN_M`` around p, for [t, t + H], altitudes alt +- (a_v +
``CONFORMANCE_OFF_NOMINAL_VERTICAL_MARGIN_M``). It is renewed once half the horizon has passed or the
aircraft has left the inner half of the disc. The state change itself is
:func:`app.services.operations.lifecycle.
publish_flight_state` (new OVN, outbox notifications, operator event).
"""

from __future__ import annotations

import math
from dataclasses import replace

from app.domain.flight.conformance import ConformanceSettings as MonitorSettings
from app.domain.flight.conformance import Reports, Violation
from app.domain.flight.off_nominal import needs_new_off_nominal, off_nominal_volume
from app.domain.flight.states import FlightState
from app.domain.volumes import OperationalVolume
from app.services.flight.promise import operation_frame
from app.services.operations.events import record_event
from app.services.operations.lifecycle import publish_flight_state
from app.services.ports import UnitOfWork
from app.services.records.flight import FlightStatus
from app.services.records.operations import OperationRecord, OperationState, VolumeKind, VolumeRecord
from app.settings import UssSettings


def off_nominal_due(uow: UnitOfWork, op: OperationRecord, reports: Reports) -> bool:
    """Does the published off-nominal volume need renewing for the newest of ``reports``?"""
    current = uow.volumes.of(op.id, VolumeKind.OFF_NOMINAL)
    if not current:
        return True
    frame = operation_frame(op)
    v = max(current, key=lambda r: r.time_end)
    ov = OperationalVolume(
        v.time_start, v.time_end, frame.geometry_to_local(v.footprint), v.altitude_lower_m, v.altitude_upper_m
    )
    i = len(reports) - 1
    return needs_new_off_nominal(ov, float(reports.t[i]), float(reports.x[i]), float(reports.y[i]))


def flight_state_change(
    uow: UnitOfWork,
    op: OperationRecord,
    state: FlightState,
    reason: str | None,
    violations: list[Violation],
    last: dict[str, float],
    settings: MonitorSettings,
    uss: UssSettings,
    nonconforming_since: float | None,
) -> OperationRecord:
    """Apply the monitor's ``state`` (the same state again renews the off-nominal volume).

    ``last``: the newest report in the operation's frame
    (:func:`app.services.flight.promise.operation_frame`):
    t, x, y, alt, gs (NaN: unknown), acc_h, acc_v. Back to Activated, the off-nominal volumes go.
    """
    new = OperationState(state.value)
    off: list[VolumeRecord] = []
    if new is not OperationState.ACTIVATED:
        frame = operation_frame(op)
        speed = last["gs"] if math.isfinite(last["gs"]) else 0.0
        ov = off_nominal_volume(
            last["t"],
            last["x"],
            last["y"],
            last["alt"],
            max(speed, op.cruise_speed_mps),
            settings,
            accuracy_h_m=last["acc_h"],
            accuracy_v_m=last["acc_v"],
        )
        off.append(
            VolumeRecord(
                operation_id=op.id,
                kind=VolumeKind.OFF_NOMINAL,
                ordinal=0,
                footprint=frame.geometry_to_wgs84(ov.footprint),
                time_start=ov.time_start,
                time_end=ov.time_end,
                altitude_lower_m=ov.altitude_lower_m,
                altitude_upper_m=ov.altitude_upper_m,
            )
        )
    status = uow.flight.get(op.id) or FlightStatus()
    off_state = new is not OperationState.ACTIVATED
    uow.flight.save(
        op.id,
        replace(
            status,
            nonconforming_since=nonconforming_since if off_state else None,
            conformance_reason=(reason or status.conformance_reason) if off_state else None,
        ),
    )
    changed = publish_flight_state(uow, op, new, uss, reason, off)
    if violations and off_state and new is not op.state:
        record_event(uow, changed, "conformance", {"violations": [v.to_dict() for v in violations[:10]]})
    if off:
        record_event(
            uow,
            changed,
            "off_nominal",
            {"volumes": len(off), "time_start": off[0].time_start, "time_end": off[0].time_end},
        )
    return changed
