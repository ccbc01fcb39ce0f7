"""Planners: the interface (``base``) and every planner, each in its own module."""

from companion.planners.base import NoValidActionError, Planner, PlanningContext

__all__ = ["NoValidActionError", "Planner", "PlanningContext"]
