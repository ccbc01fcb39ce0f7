"""What the flight measured for the report: planner answers, deadlines missed, energy left at the end."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class FlightStats:
    """Figures the flight phases record as they fly (read by ``outputs.report_build``).

    Attributes:
        search_t0: vehicle time (s) the search's first primitive starts (None: no search).
        planner_late / planner_late_run: deadlines missed, in all and in a row now.
        planner_errors: planner exceptions. planner_wall_s: wall seconds of every answer in time.
        left_at_home_j: budget left over home, before the landing (J).
        left_on_ground_j: budget left after the touchdown and disarm (J).
        retakes: times control was taken back after an offboard-loss failsafe.
    """

    search_t0: float | None = None
    planner_late: int = 0
    planner_late_run: int = 0
    planner_errors: int = 0
    planner_wall_s: list[float] = field(default_factory=list)
    left_at_home_j: float | None = None
    left_on_ground_j: float | None = None
    retakes: int = 0
