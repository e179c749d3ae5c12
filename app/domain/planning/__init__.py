"""Route planning: the paper's one-shot, time-aware A* with an exact visibility-graph heuristic.

``schedule(planner, ...)`` is the entry for a flight (earliest feasible departure); ``Planner.plan`` plans
one departure."""

from app.domain.planning.params import PlannerParams
from app.domain.planning.planner import Planner
from app.domain.planning.route import NoRoute, Route
from app.domain.planning.schedule import schedule

__all__ = ["NoRoute", "Planner", "PlannerParams", "Route", "schedule"]
