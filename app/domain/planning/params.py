"""Planner parameters (lengths in metres, angles in degrees, speeds in m/s, times in seconds)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.domain.bounds import above, at_least

HEURISTICS = ("visibility", "extreme_vertex")
VARIANTS = ("improved", "paper")


@dataclass(frozen=True)
class PlannerParams:
    """Tuning of the one-shot A* (paper section IV).

    * ``clearance_m``: minimum distance from every NFZ and from the operational bounds.
    * ``step_m``: arc radius r, the length of one expansion step.
    * ``arc_angle_deg``: total arc angle alpha ahead of the current heading; the largest turn at a node is
      alpha/2 (the start node expands over the full circle).
    * ``branches``: number of successors spread evenly over the arc.
    * ``merge_radius_m``: successors this close to an explored node count as the same node.
    * ``heuristic``: ``"visibility"`` (exact obstacle-aware distance to goal, admissible) or
      ``"extreme_vertex"`` (the paper's equation 3, weighted by ``omega``).
    * ``weight``: f = g + weight * h for the visibility heuristic (weighted A*): > 1 trades optimality,
      by at most that factor, for fewer expansions; 1 (default) keeps the search exact.
    * ``beta``: weight in metres of the probabilistic term beta * delta (equations 4-5), added to the
      path cost of a connection; delta in [0, 1] is the peak-normalised Gaussian density (see deconflict).
    * ``separation_m``: minimum distance to other aircraft's volumes whose time and altitude overlap.
    * ``speed_uncertainty_mps``, ``along_track_tolerance_m``: the ETA band
      (:class:`~app.domain.planning.route.EtaBand`): the aircraft drifts ahead of or behind its nominal
      progress by up to u m/s x time, and by at most the tolerance (schedule keeping; inf: no bound).
    * ``time_budget_s``: the search gives up (NoRoute) after this much CPU time of the planning thread
      (not wall time: on a shared machine a wall budget ends searches that were never given the CPU).
    * ``quad_segs``: polygon segments per quarter circle of the clearance buffer.
    * ``start_headings``: successors of the start node, spread over the full circle.
    * ``max_detour_ratio``: the search gives up (NoRoute) once every open path would be longer than
      this times the static shortest length (the scheduler then tries a later departure).
    * ``quick_detour_ratio``, ``quick_expansions``, ``quick_merge_radius_m``: the scheduler's first pass
      tries every departure slot with this tighter detour limit, at most this many expansions and this
      coarser node merging (cheap searches) before its second pass allows ``max_detour_ratio``, the time
      budget and ``merge_radius_m``: a 30-s delay costs less flight time than a
      long detour, and hopeless slots fail fast.
    * ``quick_weight``: the quick pass's search is weighted A* (f = g + quick_weight * h) whenever there
      is something to check in time (occupancy or time-windowed NFZs); a static search stays exact. Under
      traffic an exact A* whose shortest path is blocked in time must expand every node cheaper than the
      detour (the whole ellipse up to the time wall, thousands of nodes on a 30-km metro route) and hits
      the quick cap; the weighted one dives past the wall. Its route is at most quick_weight times the
      slot's shortest conflict-free one, and within ``quick_detour_ratio``. ``full_weight``: the same for
      the second pass (within ``max_detour_ratio``); 1 (the default) keeps it exact: the quick pass was
      already the approximate one (coarser merging, capped), the second stays the paper's exact search.
      Without time checks both passes use ``weight``. Figures: benchmarks/results/metro_capacity.txt.
    * ``window_s``: None checks each connection over its ETA window (the paper). A number (the OV window
      t_d, seconds) checks exactly the provisional corridor the flight will hold, window by window (see
      :mod:`app.domain.planning.timing`), with ``window_margin_s`` (the OVs' time margin) and
      ``arrival_tail_s`` (how long the destination stays held after the slowest arrival).
    * ``variant``: ``"improved"`` (aimed successor, f-based cell merging, rope pull) or ``"paper"`` (the
      paper's A* as written: arc successors only, g-based merging within the merge radius, no rope pull);
      see :mod:`app.domain.planning.astar` and :meth:`paper`.
    """

    clearance_m: float = 50.0
    step_m: float = 300.0
    arc_angle_deg: float = 90.0
    branches: int = 7
    merge_radius_m: float = 120.0
    heuristic: str = "visibility"
    omega: float = 1.2
    weight: float = 1.0
    beta: float = 200.0
    separation_m: float = 50.0
    speed_uncertainty_mps: float = 1.0
    along_track_tolerance_m: float = math.inf
    time_budget_s: float = 2.0
    quad_segs: int = 8
    start_headings: int = 16
    max_detour_ratio: float = 2.0
    quick_detour_ratio: float = 1.25
    quick_expansions: int = 200
    quick_merge_radius_m: float = 200.0
    quick_weight: float = 1.5
    full_weight: float = 1.0
    window_s: float | None = None
    window_margin_s: float = 2.0
    arrival_tail_s: float = 0.0
    variant: str = "improved"

    def __post_init__(self) -> None:
        problems = [
            *at_least(self, 0, "clearance_m", "separation_m", "along_track_tolerance_m"),  # metres
            *at_least(self, 0, "beta", "speed_uncertainty_mps"),
            *above(self, 0, "step_m", "merge_radius_m", "quick_merge_radius_m", "time_budget_s"),
            *at_least(self, 1, "branches", "quick_expansions", "quad_segs"),  # counts
            *at_least(self, 1, "omega", "weight", "quick_weight", "full_weight", "max_detour_ratio"),
            *at_least(self, 3, "start_headings"),
        ]
        if not 0 < self.arc_angle_deg <= 360:
            problems.append("arc_angle_deg must be in (0, 360]")
        if self.heuristic not in HEURISTICS:
            problems.append(f"heuristic must be one of {HEURISTICS}")
        if not 1.0 <= self.quick_detour_ratio <= self.max_detour_ratio:
            problems.append("quick_detour_ratio must be in [1, max_detour_ratio]")
        if self.window_s is not None and not self.window_s > 0:
            problems.append("window_s must be > 0 (or None)")
        if not (self.window_margin_s >= 0 and self.arrival_tail_s >= 0):
            problems.append("window_margin_s and arrival_tail_s must be >= 0")
        if self.variant not in VARIANTS:
            problems.append(f"variant must be one of {VARIANTS}")
        if problems:
            raise ValueError("invalid planner parameters: " + "; ".join(problems))

    @property
    def max_turn_rad(self) -> float:
        """Largest heading change at a node (radians): alpha / 2."""
        return math.radians(self.arc_angle_deg) / 2.0

    @classmethod
    def paper(cls, **overrides: object) -> PlannerParams:
        """The paper's A* (section IV): its variant and its heuristic (the extreme-vertex one, equation 3,
        omega 1.2); other fields as given, else the defaults. The paper gives no merge distance: its disc
        gets the area of the improved planner's merge cell (radius = cell / sqrt(pi), 67.7 m for 120 m), so
        both keep about the same node density."""
        fields: dict[str, object] = {
            "variant": "paper",
            "heuristic": "extreme_vertex",
            "omega": 1.2,
            "merge_radius_m": cls.merge_radius_m / math.sqrt(math.pi),
        }
        fields.update(overrides)
        return cls(**fields)  # type: ignore[arg-type]
