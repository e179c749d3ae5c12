"""ASTM F3548-21 planning rules as one explicit decision table, plus the intent checks around it.

Pure: no I/O, no clock (``now`` is passed in, POSIX seconds). Priorities are F3548 ordinals (higher
number = higher priority). Volumes are :class:`app.domain.volume4d.Volume4D` (WGS84 lon/lat, metres
W84, POSIX seconds).

**The priority table (SCD0015-SCD0050).** A planning *action* moves one of our operational intents
into a nominal state:

* ``PLAN``: a new intent becomes Accepted (no earlier version, so never a pre-existing conflict);
* ``MODIFY_ACCEPTED``: an Accepted intent is replaced by a new Accepted version;
* ``ACTIVATE``: an intent becomes Activated (from Accepted, or directly from nothing);
* ``MODIFY_ACTIVATED``: an Activated intent is replaced by a new Activated version;
* ``OFF_NOMINAL``: the intent becomes Nonconforming or Contingent (the aircraft already is off its
  plan; F3548 puts no priority check on it, the off-nominal volumes simply become known to others).

For each *other* intent that the new volumes conflict with, :data:`TABLE` says whether the action may
proceed, from the other's priority relative to ours (``HIGHER``, ``EQUAL``, ``LOWER``), whether our
previous version already conflicted with that intent (``preexisting``), and the jurisdiction switch
for same-priority conflicts (``same_priority_allowed``; the service's ``USS_ALLOW_SAME_PRIORITY_CONFLICTS``).
Every row names the requirement it implements. The only relief for a pre-existing conflict is the
modification of an Activated intent (SCD0030, SCD0050): an aircraft already flying into a conflict may
still update its plan. A planned (Accepted) intent gets no such relief (SCD0020, SCD0040), nor does an
activation (SCD0025, SCD0045).

**Intent checks (OPIN0015-OPIN0040, USS0105).** :func:`intent_problems` returns what forbids an
intent before any conflict is looked at: a start beyond the plan horizon (OPIN0030, for a new or
modified Accepted intent), an end already in the past (the "recently ended" flight: USS0105,1 with
GEN0100/GEN0105's synchronised clock), too many vertices (OPIN0020), off-nominal volumes in a nominal
state (OPIN0015), a transition the F3548 lifecycle does not have (e.g. Activated back to Accepted).
:func:`discoverable` says which states are shared (OPIN0025: Accepted onwards;
OPIN0040: an ended, closed or cancelled intent is gone). :func:`may_change` is OPIN0035: only the
managing USS changes its intents.

**Intersection precision (GEN0500).** Two volumes whose footprints or altitude bands overlap by
``INTERSECTION_MINIMUM_PRECISION_M`` (1 cm) or more must conflict; two separated by more than 1 cm must
not. Between the two the standard leaves the answer free. :func:`volumes_conflict` decides at the
midpoint, ``CONFLICT_TOLERANCE_M`` = 5 mm: they conflict when their time ranges overlap (open
intervals: touching in time is no conflict) and both the vertical gap and the horizontal distance
(footprints in a local metric frame) are below 5 mm. Numerical error (the local frame's distortion is
below 1e-5 of the distance to its centre, i.e. under 0.1 mm for volumes within 10 m of it) is far
below the 5-mm margin on either side. :meth:`Volume4D.intersects` (used by the planner and the contract
commit) is the tolerance-0 form of the same rule: touching footprints intersect, touching altitude
bands do not; both satisfy GEN0500's two bounds.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import StrEnum

import shapely

from app.domain.geo import LocalFrame
from app.domain.volume4d import Volume4D

# -------------------------------------------------------------------- constants (F3548-21 Table 1)

#: IntersectionMinimumPrecision: 1 cm (GEN0500).
INTERSECTION_MINIMUM_PRECISION_M = 0.01
#: The decision point between "must conflict" (overlap >= 1 cm) and "must not" (spacing > 1 cm).
CONFLICT_TOLERANCE_M = INTERSECTION_MINIMUM_PRECISION_M / 2.0
#: OiMaxPlanHorizon: 30 days (OPIN0030).
OI_MAX_PLAN_HORIZON_S = 30 * 86400.0
#: OiMaxVertices: 10,000 vertices over all volumes of one intent (OPIN0020); a circle counts 1.
OI_MAX_VERTICES = 10_000
#: TimeSyncMaxDifferentialSeconds: 5 s (GEN0100).
TIME_SYNC_MAX_DIFFERENTIAL_S = 5.0

NOMINAL_STATES = ("Accepted", "Activated")
OFF_NOMINAL_STATES = ("Nonconforming", "Contingent")
SHARED_STATES = NOMINAL_STATES + OFF_NOMINAL_STATES


class Action(StrEnum):
    """What a planning request does to one of our intents (see the module docstring)."""

    PLAN = "plan"
    MODIFY_ACCEPTED = "modify_accepted"
    ACTIVATE = "activate"
    MODIFY_ACTIVATED = "modify_activated"
    OFF_NOMINAL = "off_nominal"


class Relative(StrEnum):
    """The other intent's priority relative to ours."""

    HIGHER = "higher"
    EQUAL = "equal"
    LOWER = "lower"


@dataclass(frozen=True)
class Decision:
    """The table's answer for one (action, other intent) pair."""

    allowed: bool
    requirement: str
    reason: str


def _ok(requirement: str, reason: str) -> Decision:
    return Decision(True, requirement, reason)


def _no(requirement: str, reason: str) -> Decision:
    return Decision(False, requirement, reason)


_LOWER = "a conflict with a lower-priority intent is allowed"
_SAME_OK = "the jurisdiction allows conflicts between intents of equal priority"
_OFF = "an off-nominal intent reports reality: no priority check (Nonconforming/Contingent)"
_PRE = "the conflict existed before this modification of an Activated intent"

H, E, L = Relative.HIGHER, Relative.EQUAL, Relative.LOWER
P, MP, A, MA, ON = (
    Action.PLAN,
    Action.MODIFY_ACCEPTED,
    Action.ACTIVATE,
    Action.MODIFY_ACTIVATED,
    Action.OFF_NOMINAL,
)

#: (action, other's priority, pre-existing conflict, same-priority conflicts allowed) -> decision.
#: PLAN never has a pre-existing conflict (there is no earlier version), so it has no such rows.
TABLE: dict[tuple[Action, Relative, bool, bool], Decision] = {
    # ---- planning a new intent (SCD0015, SCD0035)
    (P, H, False, False): _no("SCD0015", "planning into a conflict with a higher-priority intent"),
    (P, H, False, True): _no("SCD0015", "planning into a conflict with a higher-priority intent"),
    (P, E, False, False): _no("SCD0035", "planning into a conflict with an equal-priority intent"),
    (P, E, False, True): _ok("SCD0035", _SAME_OK),
    (P, L, False, False): _ok("SCD0015", _LOWER),
    (P, L, False, True): _ok("SCD0015", _LOWER),
    # ---- modifying an Accepted intent (SCD0020, SCD0040): no relief for a pre-existing conflict
    (MP, H, False, False): _no("SCD0020", "modifying a planned intent into a higher-priority conflict"),
    (MP, H, False, True): _no("SCD0020", "modifying a planned intent into a higher-priority conflict"),
    (MP, H, True, False): _no(
        "SCD0020", "a planned intent in conflict with a higher priority may not change"
    ),
    (MP, H, True, True): _no("SCD0020", "a planned intent in conflict with a higher priority may not change"),
    (MP, E, False, False): _no("SCD0040", "modifying a planned intent into an equal-priority conflict"),
    (MP, E, False, True): _ok("SCD0040", _SAME_OK),
    (MP, E, True, False): _no(
        "SCD0040", "a planned intent in conflict with an equal priority may not change"
    ),
    (MP, E, True, True): _ok("SCD0040", _SAME_OK),
    (MP, L, False, False): _ok("SCD0020", _LOWER),
    (MP, L, False, True): _ok("SCD0020", _LOWER),
    (MP, L, True, False): _ok("SCD0020", _LOWER),
    (MP, L, True, True): _ok("SCD0020", _LOWER),
    # ---- activating (SCD0025, SCD0045): no relief for a pre-existing conflict
    (A, H, False, False): _no("SCD0025", "activating into a conflict with a higher-priority intent"),
    (A, H, False, True): _no("SCD0025", "activating into a conflict with a higher-priority intent"),
    (A, H, True, False): _no("SCD0025", "activating while in conflict with a higher-priority intent"),
    (A, H, True, True): _no("SCD0025", "activating while in conflict with a higher-priority intent"),
    (A, E, False, False): _no("SCD0045", "activating into a conflict with an equal-priority intent"),
    (A, E, False, True): _ok("SCD0045", _SAME_OK),
    (A, E, True, False): _no("SCD0045", "activating while in conflict with an equal-priority intent"),
    (A, E, True, True): _ok("SCD0045", _SAME_OK),
    (A, L, False, False): _ok("SCD0025", _LOWER),
    (A, L, False, True): _ok("SCD0025", _LOWER),
    (A, L, True, False): _ok("SCD0025", _LOWER),
    (A, L, True, True): _ok("SCD0025", _LOWER),
    # ---- modifying an Activated intent (SCD0030, SCD0050): a pre-existing conflict may remain
    (MA, H, False, False): _no("SCD0030", "modifying an activated intent into a higher-priority conflict"),
    (MA, H, False, True): _no("SCD0030", "modifying an activated intent into a higher-priority conflict"),
    (MA, H, True, False): _ok("SCD0030", _PRE),
    (MA, H, True, True): _ok("SCD0030", _PRE),
    (MA, E, False, False): _no("SCD0050", "modifying an activated intent into an equal-priority conflict"),
    (MA, E, False, True): _ok("SCD0050", _SAME_OK),
    (MA, E, True, False): _ok("SCD0050", _PRE),
    (MA, E, True, True): _ok("SCD0050", _SAME_OK),
    (MA, L, False, False): _ok("SCD0030", _LOWER),
    (MA, L, False, True): _ok("SCD0030", _LOWER),
    (MA, L, True, False): _ok("SCD0030", _LOWER),
    (MA, L, True, True): _ok("SCD0030", _LOWER),
    # ---- becoming Nonconforming or Contingent: reality, never refused for a conflict
    (ON, H, False, False): _ok("SCD0015-SCD0050", _OFF),
    (ON, H, False, True): _ok("SCD0015-SCD0050", _OFF),
    (ON, H, True, False): _ok("SCD0015-SCD0050", _OFF),
    (ON, H, True, True): _ok("SCD0015-SCD0050", _OFF),
    (ON, E, False, False): _ok("SCD0015-SCD0050", _OFF),
    (ON, E, False, True): _ok("SCD0015-SCD0050", _OFF),
    (ON, E, True, False): _ok("SCD0015-SCD0050", _OFF),
    (ON, E, True, True): _ok("SCD0015-SCD0050", _OFF),
    (ON, L, False, False): _ok("SCD0015-SCD0050", _OFF),
    (ON, L, False, True): _ok("SCD0015-SCD0050", _OFF),
    (ON, L, True, False): _ok("SCD0015-SCD0050", _OFF),
    (ON, L, True, True): _ok("SCD0015-SCD0050", _OFF),
}


def relative(ours: int, theirs: int) -> Relative:
    """The other intent's priority (``theirs``) relative to ``ours``."""
    if theirs > ours:
        return Relative.HIGHER
    return Relative.EQUAL if theirs == ours else Relative.LOWER


def decide(
    action: Action, ours: int, theirs: int, preexisting: bool, same_priority_allowed: bool
) -> Decision:
    """The table's decision for a conflict of ``action`` (our priority ``ours``) with priority ``theirs``."""
    if action is Action.PLAN and preexisting:
        raise ValueError("a new intent has no earlier version, so no pre-existing conflict")
    return TABLE[(action, relative(ours, theirs), bool(preexisting), bool(same_priority_allowed))]


@dataclass(frozen=True)
class ConflictFact:
    """One other intent our new volumes conflict with: its id, priority, and whether we already did."""

    other_id: str
    priority: int
    preexisting: bool = False


@dataclass(frozen=True)
class Blocked:
    """The first conflict that forbids an action."""

    other_id: str
    decision: Decision


def first_blocking(
    action: Action, ours: int, conflicts: Iterable[ConflictFact], same_priority_allowed: bool
) -> Blocked | None:
    """The first conflict the table forbids, or None when every conflict is allowed."""
    for c in conflicts:
        pre = c.preexisting and action is not Action.PLAN
        d = decide(action, ours, c.priority, pre, same_priority_allowed)
        if not d.allowed:
            return Blocked(c.other_id, d)
    return None


# -------------------------------------------------------------------- state transitions

#: F3548 lifecycle of one of our intents (None: it does not exist yet / is removed).
VALID_TRANSITIONS: dict[str | None, frozenset[str | None]] = {
    None: frozenset({"Accepted", "Activated"}),
    "Accepted": frozenset({None, "Accepted", "Activated", "Nonconforming", "Contingent"}),
    "Activated": frozenset({None, "Activated", "Nonconforming", "Contingent"}),
    "Nonconforming": frozenset({None, "Nonconforming", "Activated", "Contingent"}),
    "Contingent": frozenset({None, "Contingent"}),
}


def transition_allowed(current: str | None, target: str | None) -> bool:
    """May an intent in ``current`` (None: none yet) move to ``target`` (None: removed)?"""
    return target in VALID_TRANSITIONS.get(current, frozenset())


def action_for(current: str | None, target: str) -> Action:
    """The planning action that moves an intent from ``current`` (None: new) to ``target``.

    Raises ValueError for a transition F3548 does not allow (e.g. Activated back to Accepted).
    """
    if not transition_allowed(current, target):
        raise ValueError(f"an intent cannot go from {current or 'nothing'} to {target}")
    if target in OFF_NOMINAL_STATES:
        return Action.OFF_NOMINAL
    if target == "Accepted":
        return Action.PLAN if current is None else Action.MODIFY_ACCEPTED
    # target Activated
    return Action.MODIFY_ACTIVATED if current in ("Activated", "Nonconforming") else Action.ACTIVATE


# -------------------------------------------------------------------- intent checks (OPIN, USS0105)


@dataclass(frozen=True)
class IntentProblem:
    requirement: str
    reason: str


def vertex_count(volumes: Iterable[Volume4D], circles: int = 0) -> int:
    """Vertices over ``volumes`` (polygons) plus ``circles`` (an outline_circle counts 1, OPIN0020)."""
    return sum(len(v.outline) for v in volumes) + circles


def intent_problems(
    target: str,
    current: str | None,
    nominal: Sequence[Volume4D],
    off_nominal: Sequence[Volume4D],
    now: float,
    vertices: int | None = None,
) -> list[IntentProblem]:
    """What forbids an intent moving to ``target`` with these volumes, before any conflict check.

    ``vertices`` overrides the polygon vertex count (callers that parsed circles count them as 1).
    An empty list means the intent is valid.
    """
    out: list[IntentProblem] = []
    vols = list(nominal) + list(off_nominal)
    if not vols:
        return [IntentProblem("OPIN0025", "an operational intent needs at least one volume")]
    t0 = min(v.time_start for v in vols)
    t1 = max(v.time_end for v in vols)
    if not (math.isfinite(t0) and math.isfinite(t1)):
        out.append(IntentProblem("USS0105,1", "every volume needs a start and an end time"))
    if target == "Accepted" and t0 > now + OI_MAX_PLAN_HORIZON_S:
        out.append(
            IntentProblem("OPIN0030", "the intent starts more than OiMaxPlanHorizon (30 days) from now")
        )
    if target in SHARED_STATES and t1 < now:
        out.append(IntentProblem("USS0105,1", "the intent's end time is in the past"))
    n = vertex_count(vols) if vertices is None else vertices
    if n > OI_MAX_VERTICES:
        out.append(IntentProblem("OPIN0020", f"{n} vertices over all volumes (max OiMaxVertices=10000)"))
    if target in NOMINAL_STATES and off_nominal:
        out.append(
            IntentProblem("OPIN0015", f"an intent in state {target} may not carry off-nominal volumes")
        )
    if target in OFF_NOMINAL_STATES and not off_nominal:
        out.append(IntentProblem("OPIN0015", f"an intent in state {target} needs off-nominal volumes"))
    if not transition_allowed(current, target):
        out.append(
            IntentProblem("F3548 lifecycle", f"an intent cannot go from {current or 'nothing'} to {target}")
        )
    return out


def discoverable(state: str | None) -> bool:
    """Is an intent in ``state`` shared with others? (OPIN0025; OPIN0040: ended/cancelled ones are gone)."""
    return state in SHARED_STATES


def may_change(manager: str, caller: str) -> bool:
    """OPIN0035: only the USS that manages an intent may modify or delete it."""
    return manager == caller


# -------------------------------------------------------------------- GEN0500


def vertical_gap(a: Volume4D, b: Volume4D) -> float:
    """Metres between the altitude bands (negative: they overlap by that much)."""
    return max(a.altitude_lower, b.altitude_lower) - min(a.altitude_upper, b.altitude_upper)


def horizontal_distance(a: Volume4D, b: Volume4D, frame: LocalFrame | None = None) -> float:
    """Metres between the footprints in a local plane (0 when they touch or overlap)."""
    if frame is None:
        lon = (min(a.bounds()[0], b.bounds()[0]) + max(a.bounds()[2], b.bounds()[2])) / 2
        lat = (min(a.bounds()[1], b.bounds()[1]) + max(a.bounds()[3], b.bounds()[3])) / 2
        frame = LocalFrame(lon, lat)
    return float(shapely.distance(a.footprint_local(frame), b.footprint_local(frame)))


def _far_apart(a: Volume4D, b: Volume4D) -> bool:
    """Cheap prefilter: bounding boxes more than ~1 m apart (1e-5 degrees) cannot be within 5 mm."""
    (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = a.bounds(), b.bounds()
    m = 1e-5
    return ax0 > bx1 + m or bx0 > ax1 + m or ay0 > by1 + m or by0 > ay1 + m


def volumes_conflict(a: Volume4D, b: Volume4D, frame: LocalFrame | None = None) -> bool:
    """GEN0500 4D conflict: time ranges overlap, and vertical gap and horizontal distance < 5 mm."""
    if not (a.time_start < b.time_end and b.time_start < a.time_end):
        return False
    if vertical_gap(a, b) >= CONFLICT_TOLERANCE_M:
        return False
    if _far_apart(a, b):
        return False
    return horizontal_distance(a, b, frame) < CONFLICT_TOLERANCE_M


def any_conflict(
    ours: Iterable[Volume4D], theirs: Sequence[Volume4D], frame: LocalFrame | None = None
) -> bool:
    """True when any of ``ours`` conflicts with any of ``theirs`` (GEN0500)."""
    return any(volumes_conflict(a, b, frame) for a in ours for b in theirs)
