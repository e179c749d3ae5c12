"""The A*'s successors (paper section IV-A), local metres: the arc pattern, the static checks
(memoised per goal), the time checks of the legs, and the :class:`Expander` doing all three for a node
(see :mod:`app.domain.planning.astar`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from app.domain.planning.params import PlannerParams
from app.domain.planning.timing import FlightTiming
from app.domain.planning.visibility import StaticGeometry

SUCC_MEMO_LIMIT = 50_000  # memoised static expansions per goal before the memo starts afresh

Point = tuple[float, float]


def angle_diff(a: float, b: float) -> float:
    """a - b wrapped to [-pi, pi) (radians)."""
    return (a - b + math.pi) % (2.0 * math.pi) - math.pi


def check_legs_in_time(
    timing: FlightTiming | None, src: Point, cand: np.ndarray, ok: np.ndarray, steps: np.ndarray, dist0: float
) -> tuple[np.ndarray, np.ndarray]:
    """Time part of an expansion: the statically clear legs src -> cand flown from distance ``dist0``
    (metres) that are also clear in time, and their delta (0 where unchecked)."""
    ok = ok.copy()
    delta = np.zeros(len(cand))
    if timing is not None and ok.any():
        idx = np.nonzero(ok)[0]
        tv_ok, dl = timing.check_legs(
            np.repeat(np.array([src]), len(idx), axis=0), cand[idx], dist0, dist0 + steps[idx]
        )
        ok[idx] = tv_ok
        delta[idx] = dl
    return ok, delta


# ---------------------------------------------------------------------------------------------- successors
@dataclass(frozen=True)
class Arcs:
    """The successor pattern: radius r (metres), the arc offsets and the start node's full circle
    (radians), and the largest turn (radians, with a 1e-9 tolerance)."""

    r: float
    arc: np.ndarray
    circle: np.ndarray
    max_turn: float

    @classmethod
    def of(cls, p: PlannerParams) -> Arcs:
        arc = np.linspace(-p.max_turn_rad, p.max_turn_rad, p.branches) if p.branches > 1 else np.zeros(1)
        circle = np.linspace(0.0, 2.0 * math.pi, p.start_headings, endpoint=False)
        return cls(p.step_m, arc, circle, p.max_turn_rad + 1e-9)

    def points(self, px: float, py: float, ph: float) -> np.ndarray:
        """Arc successors of (px, py) with incoming heading ph (NaN: the start, full circle)."""
        angles = self.circle if math.isnan(ph) else ph + self.arc
        return np.column_stack([px + self.r * np.cos(angles), py + self.r * np.sin(angles)])

    def toward(self, px: float, py: float, ph: float, tx: float, ty: float, dt: float) -> Point | None:
        """The successor aimed at (tx, ty) at distance dt, clipped to r; None beyond the turn limit."""
        if dt <= 1e-9:
            return None
        ang = math.atan2(ty - py, tx - px)
        if not (math.isnan(ph) or abs(angle_diff(ang, ph)) <= self.max_turn):
            return None
        return (tx, ty) if dt <= self.r else (px + self.r * (tx - px) / dt, py + self.r * (ty - py) / dt)


StaticExpansion = tuple[np.ndarray, np.ndarray, np.ndarray, int]
"""(candidates (n, 2), statically clear (n,), step lengths (n,), index of the aimed/goal one or -1)."""


def static_successors(
    geom: StaticGeometry, arcs: Arcs, px: float, py: float, ph: float, extra: Point | None
) -> StaticExpansion:
    """The arc successors plus ``extra`` (aimed or goal successor, last), with their static checks."""
    cand = arcs.points(px, py, ph)
    extra_idx = -1
    if extra is not None:
        cand = np.vstack([cand, extra])
        extra_idx = len(cand) - 1
    ok = geom.segments_clear(np.repeat(np.array([[px, py]]), len(cand), axis=0), cand)
    steps = np.hypot(cand[:, 0] - px, cand[:, 1] - py)
    return cand, ok, steps, extra_idx


class SuccessorMemo:
    """Memoised static expansions, keyed by node position, heading and target; starts afresh beyond
    ``SUCC_MEMO_LIMIT`` entries. ``store`` None: no memo."""

    def __init__(self, store: dict | None) -> None:
        self.store = store

    def get(self, key: tuple) -> StaticExpansion | None:
        return None if self.store is None else self.store.get(key)

    def put(self, key: tuple, static: StaticExpansion) -> StaticExpansion:
        store = self.store
        if store is not None:
            if len(store) > SUCC_MEMO_LIMIT:
                store.clear()
            store[key] = static
        return static


class Expansion(NamedTuple):
    """The successors of one node: candidate positions (m, 2) and step lengths (m,) in metres, the
    probabilistic terms delta (m,) in [0, 1] of their connections (see deconflict), the indices ``valid``
    of the candidates whose connection is clear in space and time, and the index of the aimed (or goal)
    candidate or -1; ``reached``: that successor lands on its target ``target``."""

    points: np.ndarray
    steps: np.ndarray
    delta: np.ndarray
    valid: np.ndarray
    aimed: int
    target: Point
    reached: bool


class Expander:
    """Successor generation: the static pattern (memoised), then the time checks and the cost.

    ``improved``: the arcs plus the successor aimed at the node's heuristic target; ``paper``: the arcs
    plus the goal itself once it is within r (and the turn limit)."""

    def __init__(
        self,
        geom: StaticGeometry,
        timing: FlightTiming | None,
        arcs: Arcs,
        goal: Point,
        paper: bool,
        succ_memo: dict | None,
    ) -> None:
        self.geom, self.timing, self.arcs, self.goal = geom, timing, arcs, goal
        self.paper = paper
        self.memo = SuccessorMemo(succ_memo)

    def __call__(
        self, px: float, py: float, ph: float, target: Point | None, dist0: float
    ) -> Expansion | None:
        arcs = self.arcs
        hkey = None if math.isnan(ph) else ph
        if self.paper:
            tx, ty = self.goal
            mkey: tuple = (px, py, hkey)
        else:
            tx, ty = target  # type: ignore[misc]
            mkey = (px, py, hkey, tx, ty)
        dt = math.hypot(tx - px, ty - py)
        static = self.memo.get(mkey)
        if static is None:
            extra = None if self.paper and dt > arcs.r else arcs.toward(px, py, ph, tx, ty, dt)
            static = self.memo.put(mkey, static_successors(self.geom, arcs, px, py, ph, extra))
        cand, static_ok, steps, aimed = static
        ok, delta = check_legs_in_time(self.timing, (px, py), cand, static_ok, steps, dist0)
        if not ok.any():
            return None
        return Expansion(cand, steps, delta, np.nonzero(ok)[0], aimed, (tx, ty), dt <= arcs.r)
