"""Route planning: the paper's one-shot, time-aware A* with an exact visibility-graph heuristic."""

from app.domain.planning.params import PlannerParams
from app.domain.planning.planner import Planner
from app.domain.planning.route import NoRoute, Route

__all__ = ["NoRoute", "Planner", "PlannerParams", "Route"]
