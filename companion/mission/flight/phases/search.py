"""The transit to the first node and the search loop: the planner's deadline and its fallback.

The search loop keeps the stream fed: while primitive k flies, the decision for k + 1 is asked
of the planner ``stream.planning_lead_s`` before k ends (``ask``: in the planner worker, off the
event loop) and scheduled to start exactly when k ends; if the planner misses the end of k (less
``PLAN_GUARD_S``), a brake primitive to hover (valid by construction) is flown instead and the
late answer is discarded. A planner that misses ``MAX_CONSECUTIVE_LATE`` deadlines in a row, or
fails ``MAX_PLANNER_ERRORS`` times, ends the search (outcome FAILED, after the return home).

Time is the link's vehicle clock (``sleep_vehicle``), so a fake link with a virtual clock drives
the whole loop in a unit test.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

import numpy as np

from companion.mission.core.assets import start_node_ne_m
from companion.mission.core.interrupts import Interrupt
from companion.mission.core.search_loop import Decision, StaleDecisionError
from companion.mission.core.state_machine import MissionOutcome, MissionState
from companion.mission.flight.phases.context import FlightContext
from companion.mission.flight.segments import SegmentSchedule
from companion.mission.flight.stats import FlightStats
from companion.planners.base import PlanningContext

S = MissionState
PLAN_GUARD_S = 0.1  # a decision must be ready this long (vehicle s) before the current primitive ends
FALLBACK_HOLD_S = PLAN_GUARD_S * 5  # the hover flown as the fallback when the node is at hover already
MAX_PLANNER_ERRORS = 3
# Deadlines the planner may miss in a row before the search is given up: each miss flies a brake /
# hover fallback, so a planner that can never keep up (e.g. DP at a high SITL speedup) would
# otherwise hover the whole battery away.
MAX_CONSECUTIVE_LATE = 20

Reason = tuple[MissionOutcome, str]
PlannerCall = Callable[[PlanningContext], "asyncio.Future[int]"]
"""Starts the planner on a context and gives the future of its action (e.g. run_in_executor)."""


class SearchPhase:
    """Transit and the search loop (see the module docstring).

    Args:
        ctx: the flight's collaborators. schedule: the segment schedule. ask: starts the planner.
        stats: where planner answers and misses are counted.
    """

    def __init__(self, ctx: FlightContext, schedule: SegmentSchedule, ask: PlannerCall,
                 stats: FlightStats) -> None:
        self.ctx = ctx
        self.schedule = schedule
        self.ask = ask
        self.stats = stats
        self.gave_up: Reason | None = None  # set when the planner cannot go on (late / failing)

    async def transit(self) -> None:
        """Fly a straight line from where the vehicle is to the first node (the queue is replaced)."""
        ctx = self.ctx
        here = np.asarray(ctx.link.state.position_ned_m[:2])
        start = start_node_ne_m(ctx.core.assets, here)
        ctx.to(S.TRANSIT, f"flying to the first node ({start[0]:.1f}, {start[1]:.1f}) m")
        self.schedule.line(here, start, start_s=ctx.t, replace=True)
        ctx.core.session.set_node(0, start)

    async def run(self, previous: Reason | None = None) -> Reason:
        """Search until a stop rule holds or no primitive is valid; why it ended (previous: a return
        reason already given, kept over a stop rule's)."""
        ctx = self.ctx
        core = ctx.core
        ctx.to(S.SEARCHING, f"planner {ctx.config.planner.name}, {core.monitor.left_j:.0f} J left")
        core.search_started = True
        if self.stats.search_t0 is None:
            self.stats.search_t0 = self.schedule.end_s
        while True:
            stop = self.stop_reason()
            if stop is not None:
                # the planner giving up names the real cause, over any earlier reason
                return stop if stop is self.gave_up else (previous or stop)
            ctx.refresh_energy()
            planning = core.session.context()
            if planning is None:
                return self.no_valid_reason()
            await self.decide(planning)
            await ctx.link.sleep_vehicle(max(self.plan_time() - ctx.t, 0.0))

    def plan_time(self) -> float:
        """When to plan the decision after the last scheduled primitive: lead before its end, not
        before it starts."""
        now = self.ctx.t
        end = self.schedule.end_s
        tail = self.schedule.tail
        start = tail[1] if tail is not None else now
        return max(end - self.ctx.config.stream.planning_lead_s, min(start, end), now)

    def stop_reason(self) -> Reason | None:
        """Why the search must end now (None: it goes on): the planner gave up, the operator, a limit."""
        if self.gave_up is not None:
            return self.gave_up
        ctx, lim = self.ctx, self.ctx.config.search
        if ctx.interrupts.is_raised(Interrupt.OPERATOR_STOP):
            return MissionOutcome.ABORTED_BY_OPERATOR, "stopped by the operator (SIGINT/SIGTERM)"
        if lim.max_decisions and ctx.core.session.decisions >= lim.max_decisions:
            return MissionOutcome.COMPLETED, f"{lim.max_decisions} decisions taken (search.max_decisions)"
        t0 = self.stats.search_t0
        if lim.max_time_s and t0 is not None and self.schedule.end_s - t0 >= lim.max_time_s:
            return MissionOutcome.COMPLETED, f"searched {lim.max_time_s:g} s (search.max_time_s)"
        return None

    def no_valid_reason(self) -> Reason:
        core = self.ctx.core
        if core.session.energy_limited():
            return (
                MissionOutcome.RETURNED_ON_RESERVE,
                f"no primitive leaves the return energy and the {self.ctx.config.energy.reserve_j:.0f} J "
                f"reserve ({core.monitor.left_j:.0f} J left)",
            )
        return MissionOutcome.COMPLETED, "no valid primitive at this node (area boundary / no-fly cells)"

    async def decide(self, planning: PlanningContext) -> None:
        """Ask the planner until the deadline; commit its answer, or fly the brake fallback."""
        action = await self.ask_planner(planning)
        if action is not None:
            self.commit(planning, action)

    async def ask_planner(self, planning: PlanningContext) -> int | None:
        """The planner's action, or None (fallback already flown) when it is late or fails."""
        ctx, stats = self.ctx, self.stats
        deadline = self.schedule.end_s - PLAN_GUARD_S
        loop = asyncio.get_running_loop()
        t_wall = loop.time()
        fut = self.ask(planning)
        timer = asyncio.ensure_future(ctx.link.sleep_vehicle(max(deadline - ctx.t, 0.0)))
        waits: list[asyncio.Future[Any]] = [fut, timer]
        try:
            done, _ = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        finally:
            timer.cancel()
        if fut not in done:
            stats.planner_late += 1
            stats.planner_late_run += 1
            fut.add_done_callback(lambda f: f.cancelled() or f.exception())  # the late answer is discarded
            self.fallback("planner missed the deadline")
            if stats.planner_late_run >= MAX_CONSECUTIVE_LATE:
                self.gave_up = (
                    MissionOutcome.FAILED,
                    f"planner missed {stats.planner_late_run} deadlines in a row: too slow for these "
                    "primitives at this vehicle-clock rate",
                )
            return None
        stats.planner_late_run = 0
        stats.planner_wall_s.append(loop.time() - t_wall)
        try:
            return int(fut.result())
        except Exception as exc:  # a planner bug: brake; after a few, the search cannot go on safely
            stats.planner_errors += 1
            ctx.event("planner_error", error=f"{type(exc).__name__}: {exc}")
            self.fallback(f"planner error: {exc}")
            if stats.planner_errors >= MAX_PLANNER_ERRORS:
                self.gave_up = (MissionOutcome.FAILED, f"planner failed {MAX_PLANNER_ERRORS} times: {exc}")
            return None

    def commit(self, planning: PlanningContext, action: int) -> None:
        self.ctx.refresh_energy()
        try:
            decision, idx, t0 = self.schedule.commit(planning, action)
        except (StaleDecisionError, ValueError) as exc:
            self.fallback(str(exc))
            return
        self._log_decision(decision, idx, t0)

    def _log_decision(self, decision: Decision, idx: int, t0: float) -> None:
        m = self.ctx.core.monitor
        wall = self.stats.planner_wall_s
        self.ctx.event(
            "decision",
            number=decision.number,
            segment=idx,
            t_start_s=t0,
            vertex=decision.start_vertex,
            node_ne_m=decision.start_ne_m,
            action=decision.action,
            edge=decision.edge_id,
            energy_j=decision.energy_j,
            margin_j=decision.margin_j,
            n_valid=decision.n_valid,
            plan_ms=1000 * wall[-1] if wall else None,
            spent_j=m.spent_j,
            measured_j=m.measured_j,
            committed_j=m.committed_j,
        )

    def fallback(self, why: str) -> None:
        """Brake to hover from the node (or hover there a moment if already at hover)."""
        session = self.ctx.core.session
        edge = session.brake_edge()
        self.ctx.event("fallback", why=why, brake_edge=edge, vertex=session.vertex)
        if edge < 0:
            self.schedule.hover(session.node_ne_m, FALLBACK_HOLD_S)
            return
        self.schedule.commit_edge(edge)
