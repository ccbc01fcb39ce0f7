"""The segment schedule: every segment the flight flies goes through here (pure).

Flying a segment means three things kept together: the streamer schedules it (vehicle time),
the energy monitor is charged its predicted energy (ending when it ends), and the detection
intake learns when it starts (its sensing gate is one frame per centre cell per segment;
segments dropped before they flew are withdrawn from it). :class:`SegmentSchedule` is the one
place that does all three, per kind of segment:

* :meth:`~SegmentSchedule.hold_from`: the open-ended hover the stream starts with (when offboard is
  asked for, and after control was taken back): the queue is cleared; not charged (its energy is
  measured) and not a sensing segment of its own;
* :meth:`~SegmentSchedule.line`: a straight line at the return speed (the transit to the first node,
  the flight home), charged with ``line_energy_j``; ``replace`` drops what was queued after the
  segment flying now and starts it at the time given;
* :meth:`~SegmentSchedule.commit` / :meth:`~SegmentSchedule.commit_edge`: a primitive the search
  session commits (it charges the primitive's energy) starting where the schedule ends;
* :meth:`~SegmentSchedule.hover`: a hover of a given duration at the node (the fallback when the
  node already is at hover), charged at hover power;
* :meth:`~SegmentSchedule.hold_at_end`: the open-ended hover over home after the line home.

``tail_vertex`` is the lattice vertex the scheduled segments end at (0: at hover).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from companion.mission.config.mission_config import EnergyConfig
from companion.mission.core.detections_intake import DetectionIntake
from companion.mission.core.energy_monitor import EnergyMonitor
from companion.mission.core.search_loop import Decision, SearchSession
from companion.mission.core.trajectory import EdgeSegment, HoldSegment, LineSegment, Segment, line_energy_j
from companion.mission.flight.streamer import SetpointStreamer
from companion.planners.base import PlanningContext


class SegmentSchedule:
    """Pushes to the streamer with their energy charge and sensing segment (see the module docstring).

    Args:
        streamer: the setpoint streamer. intake: the detection intake. monitor: the energy monitor.
        session: the search session (commits primitives). energy: the return flight's speed and
            acceleration. down_m: the flight altitude as NED down (m, negative up).
    """

    def __init__(self, streamer: SetpointStreamer, intake: DetectionIntake, monitor: EnergyMonitor,
                 session: SearchSession, energy: EnergyConfig, down_m: float) -> None:
        self.streamer = streamer
        self.intake = intake
        self.monitor = monitor
        self.session = session
        self.energy = energy
        self.down_m = float(down_m)
        self.tail_vertex = 0

    @property
    def end_s(self) -> float:
        """Vehicle time the last scheduled segment ends (-inf before the first; inf when open-ended)."""
        return self.streamer.end_s

    @property
    def tail(self) -> tuple[int, float, Segment] | None:
        """(index, start s, segment) of the last scheduled segment."""
        return self.streamer.tail

    def hold_from(self, ne_m: npt.ArrayLike, start_s: float) -> None:
        """Clear the queue and hover at ne_m from start_s until replaced."""
        self.streamer.clear()
        self.streamer.push(HoldSegment(np.asarray(ne_m)[:2], self.down_m), start_s=start_s)
        self.tail_vertex = 0

    def line(self, a_ne_m: npt.ArrayLike, b_ne_m: npt.ArrayLike, start_s: float | None = None,
             replace: bool = False) -> tuple[int, float]:
        """A straight line a -> b at the return speed, after the last segment (or from start_s);
        replace: drop the segments queued after the one flying now first. (index, start s)."""
        e = self.energy
        seg = LineSegment(a_ne_m, b_ne_m, self.down_m, e.return_speed_m_s, e.return_accel_m_s2)
        if replace:
            self.streamer.clear()
        idx, t0 = self.streamer.push(seg, start_s=start_s)
        if replace:
            self.intake.withdraw_from(t0)  # segments queued after the one flying now never fly
        energy_j = line_energy_j(seg.distance_m, e.return_speed_m_s, e.return_accel_m_s2, self.monitor.power)
        self.monitor.charge(float(energy_j), t0 + seg.duration_s)
        self.intake.begin_segment(idx, t0)
        self.tail_vertex = 0
        return idx, t0

    def commit(self, ctx: PlanningContext, action: int) -> tuple[Decision, int, float]:
        """The planner's action for ctx, committed (``SearchSession.commit``: StaleDecisionError /
        ValueError, nothing scheduled) and flown after the last segment. (decision, index, start s)."""
        decision = self.session.commit(ctx, action, self.end_s)
        return (decision, *self._edge(decision))

    def commit_edge(self, edge_id: int) -> tuple[Decision, int, float]:
        """A given edge from the node (a brake), committed and flown after the last segment."""
        decision = self.session.commit_edge(edge_id, self.end_s)
        return (decision, *self._edge(decision))

    def _edge(self, decision: Decision) -> tuple[int, float]:
        lattice = self.session.assets.lattice
        idx, t0 = self.streamer.push(EdgeSegment(lattice, decision.edge_id, decision.start_ne_m, self.down_m))
        self.intake.begin_segment(idx, t0)
        self.tail_vertex = int(lattice.edge_to[decision.edge_id])
        return idx, t0

    def hover(self, ne_m: npt.ArrayLike, duration_s: float) -> tuple[int, float]:
        """Hover at ne_m for duration_s after the last segment, charged at hover power. (index, start s)."""
        idx, t0 = self.streamer.push(HoldSegment(ne_m, self.down_m, duration_s=duration_s))
        self.monitor.charge(self.monitor.power.hover_w * duration_s, t0 + duration_s)
        self.intake.begin_segment(idx, t0)
        return idx, t0

    def hold_at_end(self, ne_m: npt.ArrayLike) -> None:
        """Hover at ne_m after the last segment until replaced (over home after the line home)."""
        self.streamer.push(HoldSegment(ne_m, self.down_m))
