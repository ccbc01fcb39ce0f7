"""The search and the return home of a flight: the base class of the FlightController.

The search loop keeps the stream fed: while primitive k flies, the decision for k + 1 is asked
of the planner ``stream.planning_lead_s`` before k ends (in the planner worker, off the event
loop) and scheduled to start exactly when k ends; if the planner misses the end of k, a brake
primitive to hover (valid by construction) is flown instead and the late answer is discarded.
The return flies a brake primitive (unless already at hover) and a straight line home at the
return speed, then waits until the vehicle has settled over home.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from companion.mission.core.search_loop import Decision, StaleDecisionError
from companion.mission.core.state_machine import MissionOutcome, MissionState
from companion.mission.core.trajectory import EdgeSegment, HoldSegment, LineSegment, line_energy_j
from companion.planners.base import PlanningContext

if TYPE_CHECKING:
    from companion.mission.runtime.daemon import MissionDaemon

S = MissionState
PLAN_GUARD_S = 0.1  # a decision must be ready this long (vehicle s) before the current primitive ends
HOME_TOLERANCE_M = 2.0  # close enough to home to land ...
SETTLED_SPEED_M_S = 0.5  # ... and slow enough
MAX_PLANNER_ERRORS = 3
# Deadlines the planner may miss in a row before the search is given up: each miss flies a brake /
# hover fallback, so a planner that can never keep up (e.g. DP at a high SITL speedup) would
# otherwise hover the whole battery away.
MAX_CONSECUTIVE_LATE = 20


class SearchPhases:
    """Shared flight state and helpers, the search loop and the return home."""

    def __init__(self, d: MissionDaemon) -> None:
        self.d = d
        self.cfg = d.config
        self.alt = self.cfg.altitude_m
        self.down = -self.alt
        self.tail_vertex = 0  # lattice vertex at the end of the scheduled segments
        self.search_t0: float | None = None
        self.return_reason: tuple[MissionOutcome, str] | None = None
        self.planner_late = 0
        self.planner_late_run = 0
        self.planner_errors = 0
        self.planner_wall_s: list[float] = []
        self.left_at_home_j: float | None = None  # budget left over home, before the landing (J)
        self.left_on_ground_j: float | None = None  # budget left after the touchdown and disarm (J)
        self.retakes = 0  # times control was taken back after an offboard-loss failsafe

    @property
    def link(self) -> Any:
        return self.d.link

    def to(self, state: MissionState, reason: str) -> None:
        self.d.sm.to(state, reason, self.d.t)

    def finish(self, outcome: MissionOutcome, reason: str) -> None:
        self.d.sm.finish(outcome, reason, self.d.t)

    def _push_line(
        self, a: Any, b: Any, start_s: float | None = None, clear: bool = False
    ) -> tuple[int, float]:
        d, e = self.d, self.cfg.energy
        seg = LineSegment(a, b, self.down, e.return_speed_m_s, e.return_accel_m_s2)
        if clear:
            d.streamer.clear()
        idx, t0 = d.streamer.push(seg, start_s=start_s)
        if clear:
            d.intake.withdraw_from(t0)  # segments queued after the one flying now never fly
        d.monitor.charge(
            float(line_energy_j(seg.distance_m, e.return_speed_m_s, e.return_accel_m_s2, d.monitor.power)),
            t0 + seg.duration_s,
        )
        d.intake.begin_segment(idx, t0)
        self.tail_vertex = 0
        return idx, t0

    def _push_edge(self, edge_id: int, start_ne_m: Any) -> tuple[int, float]:
        d = self.d
        idx, t0 = d.streamer.push(EdgeSegment(d.assets.lattice, edge_id, start_ne_m, self.down))
        d.intake.begin_segment(idx, t0)
        self.tail_vertex = int(d.assets.lattice.edge_to[edge_id])
        return idx, t0

    # ------------------------------------------------------------------ search
    async def _search(self) -> None:
        d = self.d
        self.to(S.SEARCHING, f"planner {self.cfg.planner.name}, {d.monitor.left_j:.0f} J left")
        d.search_started = True
        if self.search_t0 is None:
            self.search_t0 = d.streamer.end_s
        while True:
            stop = self._stop_reason()
            if stop is not None:
                # a reason set with the stop request (planner failures) names the real cause
                self.return_reason = self.return_reason or stop
                return
            d.refresh_energy()
            ctx = d.session.context()
            if ctx is None:
                self.return_reason = self._no_valid_reason()
                return
            await self._decide(ctx)
            plan_at = self._plan_time()
            await self.link.sleep_vehicle(max(plan_at - d.t, 0.0))

    def _plan_time(self) -> float:
        """When to plan the decision after the last scheduled primitive: lead before its end, not
        before it starts."""
        d = self.d
        end = d.streamer.end_s
        tail = d.streamer.tail
        start = tail[1] if tail is not None else d.t
        return max(end - self.cfg.stream.planning_lead_s, min(start, end), d.t)

    def _stop_reason(self) -> tuple[MissionOutcome, str] | None:
        d, lim = self.d, self.cfg.search
        if d.stop_requested.is_set():
            return MissionOutcome.ABORTED_BY_OPERATOR, "stopped by the operator (SIGINT/SIGTERM)"
        if lim.max_decisions and d.session.decisions >= lim.max_decisions:
            return MissionOutcome.COMPLETED, f"{lim.max_decisions} decisions taken (search.max_decisions)"
        if (
            lim.max_time_s
            and self.search_t0 is not None
            and d.streamer.end_s - self.search_t0 >= lim.max_time_s
        ):
            return MissionOutcome.COMPLETED, f"searched {lim.max_time_s:g} s (search.max_time_s)"
        return None

    def _no_valid_reason(self) -> tuple[MissionOutcome, str]:
        d = self.d
        if d.session.energy_limited():
            return (
                MissionOutcome.RETURNED_ON_RESERVE,
                f"no primitive leaves the return energy and the {self.cfg.energy.reserve_j:.0f} J reserve "
                f"({d.monitor.left_j:.0f} J left)",
            )
        return MissionOutcome.COMPLETED, "no valid primitive at this node (area boundary / no-fly cells)"

    async def _decide(self, ctx: PlanningContext) -> None:
        """Ask the planner until the deadline; commit its answer, or fly the brake fallback."""
        action = await self._ask_planner(ctx)
        if action is not None:
            self._commit(ctx, action)

    async def _ask_planner(self, ctx: PlanningContext) -> int | None:
        """The planner's action, or None (fallback already flown) when it is late or fails."""
        d = self.d
        deadline = d.streamer.end_s - PLAN_GUARD_S
        loop = asyncio.get_running_loop()
        t_wall = loop.time()
        fut = loop.run_in_executor(d.executor, d.planner.choose, ctx)
        timer = asyncio.ensure_future(self.link.sleep_vehicle(max(deadline - d.t, 0.0)))
        try:
            done, _ = await asyncio.wait({fut, timer}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            timer.cancel()
        if fut not in done:
            self.planner_late += 1
            self.planner_late_run += 1
            fut.add_done_callback(lambda f: f.exception())  # the late answer is discarded
            self._fallback("planner missed the deadline")
            if self.planner_late_run >= MAX_CONSECUTIVE_LATE:
                d.stop_requested.set()
                self.return_reason = (
                    MissionOutcome.FAILED,
                    f"planner missed {self.planner_late_run} deadlines in a row: too slow for these "
                    "primitives at this vehicle-clock rate",
                )
            return None
        self.planner_late_run = 0
        self.planner_wall_s.append(loop.time() - t_wall)
        try:
            return int(fut.result())
        except Exception as exc:  # a planner bug: brake; after a few, the search cannot go on safely
            self.planner_errors += 1
            d.event("planner_error", error=f"{type(exc).__name__}: {exc}")
            self._fallback(f"planner error: {exc}")
            if self.planner_errors >= MAX_PLANNER_ERRORS:
                d.stop_requested.set()
                self.return_reason = (
                    MissionOutcome.FAILED,
                    f"planner failed {MAX_PLANNER_ERRORS} times: {exc}",
                )
            return None

    def _commit(self, ctx: PlanningContext, action: int) -> None:
        d = self.d
        d.refresh_energy()
        try:
            decision = d.session.commit(ctx, action, d.streamer.end_s)
        except (StaleDecisionError, ValueError) as exc:
            self._fallback(str(exc))
            return
        idx, t0 = self._push_edge(decision.edge_id, decision.start_ne_m)
        self._log_decision(decision, idx, t0)

    def _log_decision(self, decision: Decision, idx: int, t0: float) -> None:
        d = self.d
        d.event(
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
            plan_ms=1000 * self.planner_wall_s[-1] if self.planner_wall_s else None,
            spent_j=d.monitor.spent_j,
            measured_j=d.monitor.measured_j,
            committed_j=d.monitor.committed_j,
        )

    def _fallback(self, why: str) -> None:
        """Brake to hover from the node (or hold there if already at hover)."""
        d = self.d
        edge = d.session.brake_edge()
        d.event("fallback", why=why, brake_edge=edge, vertex=d.session.vertex)
        if edge < 0:
            hold_s = PLAN_GUARD_S * 5
            idx, t0 = d.streamer.push(HoldSegment(d.session.node_ne_m, self.down, duration_s=hold_s))
            d.monitor.charge(d.monitor.power.hover_w * hold_s, t0 + hold_s)
            d.intake.begin_segment(idx, t0)
            return
        decision = d.session.commit_edge(edge, d.streamer.end_s)
        self._push_edge(decision.edge_id, decision.start_ne_m)

    # ------------------------------------------------------------------ return and land
    async def _return_home(self) -> None:
        """Brake (unless at hover), fly straight home, hover there until settled."""
        d = self.d
        outcome, why = self.return_reason or (MissionOutcome.COMPLETED, "search over")
        if d.stop_requested.is_set() and self.return_reason is None:
            outcome, why = MissionOutcome.ABORTED_BY_OPERATOR, "stopped by the operator"
        self.return_reason = (outcome, why)
        self.to(S.RETURNING, why)
        d.event("return", **self._energy_fields())
        if self.tail_vertex != 0:
            decision = d.session.commit_edge(d.session.brake_edge(), d.streamer.end_s)
            self._push_edge(decision.edge_id, decision.start_ne_m)
        tail = d.streamer.tail
        end_ne = tail[2].end_ne_m if tail is not None else np.asarray(self.link.state.position_ned_m[:2])
        # After control was taken back the stream holds where the vehicle was, open-ended: the
        # line home starts now instead of after it (as the transit after a resume does).
        open_ended = not math.isfinite(d.streamer.end_s)
        self._push_line(end_ne, d.monitor.home_ne_m, start_s=d.t if open_ended else None, clear=open_ended)
        arrive = d.streamer.end_s
        d.streamer.push(HoldSegment(d.monitor.home_ne_m, self.down))
        await self.link.sleep_vehicle(max(arrive - d.t, 0.0))
        await self._settle_home()
        d.refresh_energy()
        self.left_at_home_j = d.monitor.left_j
        d.event("home", arrive_s=arrive, **self._energy_fields())

    async def _settle_home(self) -> None:
        home = self.d.monitor.home_ne_m

        def settled(s: Any) -> bool:
            off = float(np.hypot(s.position_ned_m[0] - home[0], s.position_ned_m[1] - home[1]))
            return off < HOME_TOLERANCE_M and float(np.hypot(*s.velocity_ned_m_s[:2])) < SETTLED_SPEED_M_S

        with contextlib.suppress(TimeoutError):
            await self.link.wait_until(settled, self.d.wall_for(30.0), "settled over home")

    def _energy_fields(self) -> dict[str, float]:
        m = self.d.monitor
        return {
            "left_j": m.left_j,
            "measured_j": m.measured_j,
            "predicted_j": m.predicted_j,
            "committed_j": m.committed_j,
        }
