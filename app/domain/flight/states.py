"""The monitor's state machine (F3548 names): Activated, Nonconforming, Contingent.

:func:`next_state`: Activated -> Nonconforming on a violation; Nonconforming -> Activated on a
conforming report; Nonconforming -> Contingent after ``contingent_after_s`` of continuous
non-conformance (or when the operator says so). Contingent is final: F3548 has a Contingent
operational intent transition to Ended only (the interface: "This state must transition to Ended"),
so neither a conforming report nor the operator brings it back; the operator ends the flight and, to
fly on, submits a new intent (:data:`CONTINGENT_IS_FINAL`, said in the reason of the state change,
:func:`reason_for`). Times POSIX seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from app.domain.flight.conformance import Check, Violation

CONTINGENT_IS_FINAL = (
    "Contingent is final (F3548: it only ends): end the flight with POST /operations/{id}/end; "
    "to fly on, submit a new intent"
)


class FlightState(StrEnum):
    """The in-flight states the monitor moves between (F3548 names)."""

    ACTIVATED = "Activated"
    NONCONFORMING = "Nonconforming"
    CONTINGENT = "Contingent"


@dataclass(frozen=True)
class Transition:
    """The monitor's decision at ``time``: the state and when continuous non-conformance began."""

    state: FlightState
    nonconforming_since: float | None
    changed: bool
    time: float


def next_state(
    state: FlightState,
    nonconforming_since: float | None,
    conforming: bool,
    t: float,
    contingent_after_s: float,
    operator_contingent: bool = False,
) -> Transition:
    """One step of the monitor at time t (one report, or the janitor's gap check).

    Activated + violation -> Nonconforming (since t). Nonconforming + conforming -> Activated.
    Nonconforming for ``contingent_after_s`` or more (or ``operator_contingent``) -> Contingent.
    Contingent stays Contingent (only ending the operation leaves it).
    """
    if state is FlightState.CONTINGENT:
        return Transition(state, nonconforming_since, False, t)
    if operator_contingent:
        return Transition(
            FlightState.CONTINGENT, nonconforming_since if nonconforming_since is not None else t, True, t
        )
    if state is FlightState.ACTIVATED:
        if conforming:
            return Transition(state, None, False, t)
        return Transition(FlightState.NONCONFORMING, t, True, t)
    # Nonconforming
    if conforming:
        return Transition(FlightState.ACTIVATED, None, True, t)
    since = nonconforming_since if nonconforming_since is not None else t
    if t - since >= contingent_after_s:
        return Transition(FlightState.CONTINGENT, since, True, t)
    return Transition(state, since, False, t)


def run_batch(
    state: FlightState,
    nonconforming_since: float | None,
    check: Check,
    times: np.ndarray,
    contingent_after_s: float,
) -> list[Transition]:
    """Apply :func:`next_state` report by report; returns the transitions that changed the state."""
    out = []
    for vs, t in zip(check.violations, times, strict=True):
        tr = next_state(state, nonconforming_since, not vs, float(t), contingent_after_s)
        state, nonconforming_since = tr.state, tr.nonconforming_since
        if tr.changed:
            out.append(tr)
    return out


def reason_for(
    tr: Transition | None, violations: Sequence[Violation], contingent_after_s: float
) -> str | None:
    """The reason stated with a state change (operator event, F3548 publication, the map's "why")."""
    if tr is None or tr.state is FlightState.NONCONFORMING:
        return violations[0].detail if violations else None
    if tr.state is FlightState.ACTIVATED:
        return "conforming again"
    since = tr.nonconforming_since if tr.nonconforming_since is not None else tr.time
    return (
        f"nonconforming for {tr.time - since:.1f} s (Contingent after {contingent_after_s:g} s). "
        + CONTINGENT_IS_FINAL
    )
