"""The flight: preflight -> arm -> takeoff -> setpoint stream + offboard -> transit -> search -> return
-> land -> disarm, with the detours for link loss, battery critical and operator stop.

The airborne part runs as one task, supervised: a LOST link event, a battery-critical flag or
a forced stop cancels it with a reason (stopping planning and streaming at once) and the
controller decides what follows (:func:`~companion.mission.state_machine.reassess` after a
reconnection, landing where it is on a critical battery).

The search loop keeps the stream fed: while primitive k flies, the decision for k + 1 is made
``stream.planning_lead_s`` before k ends (in the planner thread) and scheduled to start exactly
when k ends; if the planner misses the end of k, a brake primitive to hover (valid by
construction) is flown instead and the late answer is discarded.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import TYPE_CHECKING, Any

import numpy as np

from companion.mission.assets import start_node_ne_m
from companion.mission.search_loop import StaleDecisionError
from companion.mission.state_machine import (
    MissionOutcome,
    MissionState,
    Reassessment,
    preflight_problems,
    reassess,
)
from companion.mission.trajectory import EdgeSegment, HoldSegment, LineSegment, line_energy_j
from companion.planners.base import PlanningContext

if TYPE_CHECKING:
    from companion.mission.daemon import MissionDaemon

S = MissionState
TELEMETRY_HZ = {
    "LOCAL_POSITION_NED": 20.0,
    "ATTITUDE": 5.0,
    "EXTENDED_SYS_STATE": 4.0,
    "SYS_STATUS": 2.0,
    "BATTERY_STATUS": 2.0,
    "HOME_POSITION": 0.5,
    "GLOBAL_POSITION_INT": 2.0,
}
PLAN_GUARD_S = 0.1  # a decision must be ready this long (vehicle s) before the current primitive ends
STREAM_WARMUP_S = 0.3  # setpoints streamed (vehicle s) before asking for offboard
HOME_TOLERANCE_M = 2.0  # close enough to home to land ...
SETTLED_SPEED_M_S = 0.5  # ... and slow enough
ALTITUDE_TOLERANCE_M = 1.0



class FlightController:
    """Drives one daemon's vehicle (see the module docstring)."""

    def __init__(self, d: MissionDaemon) -> None:
        self.d = d
        self.cfg = d.config
        self.alt = self.cfg.altitude_m
        self.down = -self.alt
        self.tail_vertex = 0  # lattice vertex at the end of the scheduled segments
        self.search_t0: float | None = None
        self.return_reason: tuple[MissionOutcome, str] | None = None
        self.planner_late = 0
        self.planner_errors = 0
        self.planner_wall_s: list[float] = []
        self.left_at_home_j: float | None = None

    @property
    def link(self) -> Any:
        return self.d.link

    def to(self, state: MissionState, reason: str) -> None:
        self.d.sm.to(state, reason, self.d.t)

    def finish(self, outcome: MissionOutcome, reason: str) -> None:
        self.d.sm.finish(outcome, reason, self.d.t)

    # ------------------------------------------------------------------ top level
    async def fly(self) -> None:
        d = self.d
        await self.link.wait_vehicle(self.cfg.timeouts.discovery_s)
        self.to(
            S.PREFLIGHT, f"{self.link.autopilot.value} vehicle {self.link.target_system} on {d.connection}"
        )
        await self.link.request_telemetry(TELEMETRY_HZ)
        st = await self._telemetry_ready()
        if st.armed and st.in_air:
            d.monitor.start(st.battery_consumed_j, d.carried_j)
            self.to(S.STARTING_OFFBOARD, "vehicle already flying (resumed mission)")
            mode = "resume"
        else:
            problems = preflight_problems(
                autopilot_known=self.link.autopilot is not None,
                battery_pct=st.battery_remaining_pct,
                critical_pct=self.cfg.energy.battery_critical_pct,
                landed_state_known=st.landed is not None,
                home_set=st.home_set,
            )
            if problems or d.stop_requested.is_set():
                why = "; ".join(problems) if problems else "stopped by the operator before takeoff"
                self.finish(
                    MissionOutcome.PREFLIGHT_FAILED if problems else MissionOutcome.ABORTED_BY_OPERATOR, why
                )
                return
            await self._arm_and_take_off()
            mode = "search"
        await self._airborne_loop(mode)

    async def _telemetry_ready(self) -> Any:
        """Wait (a few seconds) for position, battery and home to be known."""
        with contextlib.suppress(TimeoutError):
            return await self.link.wait_until(
                lambda s: s.battery_remaining_pct is not None and s.home_set and s.landed is not None,
                max(self.d.wall_for(5.0), 2.0),
                "position, battery and home known",
            )
        return self.link.state

    async def _arm_and_take_off(self) -> None:
        d = self.d
        st = self.link.state
        self.to(S.ARMING, f"preflight ok: battery {st.battery_remaining_pct:.0f} %, home set")
        d.monitor.start(st.battery_consumed_j, d.carried_j)
        await self.link.arm()
        self.to(S.TAKING_OFF, f"armed; climbing to {self.alt:g} m")
        await self.link.takeoff(self.alt)
        await self.link.wait_until(
            lambda s: bool(s.in_air) and -s.position_ned_m[2] >= self.alt - ALTITUDE_TOLERANCE_M,
            d.wall_for(self.cfg.timeouts.takeoff_s),
            f"reach {self.alt:g} m",
        )
        d.monitor.sync()

    async def _airborne_loop(self, mode: str) -> None:
        """Run airborne phases until the mission ends, handling link loss and battery-critical."""
        d = self.d
        while d.sm.outcome is None:
            why = await self._supervised(self._airborne(mode))
            if why == "done":
                return
            if why == "battery":
                await self._land_here(
                    MissionOutcome.ABORTED_BATTERY_CRITICAL,
                    f"battery at {self.link.state.battery_remaining_pct} %",
                )
                return
            if why == "force":
                self.finish(
                    MissionOutcome.ABORTED_BY_OPERATOR, "forced stop (second SIGINT): vehicle told to hold"
                )
                return
            next_mode = await self._after_link_loss()
            if next_mode is None:
                return
            mode = next_mode

    async def _supervised(self, coro: Any) -> str:
        """Run the airborne coroutine; 'done', or why it was cancelled: 'link', 'battery', 'force'."""
        d = self.d
        task = d.spawn(coro, "airborne")
        watch = {"link": d.link_lost, "battery": d.battery_critical, "force": d.force_requested}
        waits = {name: asyncio.ensure_future(ev.wait()) for name, ev in watch.items()}
        try:
            done, _ = await asyncio.wait({task, *waits.values()}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for w in waits.values():
                w.cancel()
        if task in done:
            task.result()  # re-raise its error
            return "done"
        why = next(name for name, w in waits.items() if w in done)
        await d.cancel("airborne", f"airborne phase stopped: {why}")
        await d.cancel("stream", f"stream stopped: {why}")
        return why

    # ------------------------------------------------------------------ airborne phases
    async def _airborne(self, mode: str) -> None:
        await self._start_offboard()
        if mode in ("search", "resume"):
            await self._transit()
            await self._search()
        await self._return_home()
        await self._land_at_home()

    async def _start_offboard(self) -> None:
        d = self.d
        if d.sm.state is not S.STARTING_OFFBOARD:
            self.to(S.STARTING_OFFBOARD, "at altitude; starting the setpoint stream")
        pos = self.link.state.position_ned_m
        d.streamer.clear()
        d.streamer.push(HoldSegment(pos[:2], self.down), start_s=d.t)
        self.tail_vertex = 0
        d.spawn(self._stream(), "stream")
        await self.link.sleep_vehicle(STREAM_WARMUP_S)
        await self.link.start_offboard()
        await self.link.wait_until(
            lambda s: s.mode_name in ("OFFBOARD", "GUIDED"), d.wall_for(3.0) + 1.0, "offboard mode"
        )

    async def _stream(self) -> None:
        """Send one setpoint every 1 / rate_hz vehicle s, on an absolute schedule."""
        d = self.d
        period = 1.0 / self.cfg.stream.rate_hz
        d.gaps.start_run()
        next_t = d.t
        last_clamps = d.streamer.clamps
        while True:
            now = d.t
            sp = d.streamer.setpoint_at(now)
            self.link.send_setpoint(sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2, sp.yaw_rad)
            d.gaps.sent_at(now)
            if sp.clamped and d.streamer.clamps - last_clamps >= 1 and d.streamer.clamps % 50 == 1:
                d.event("geofence", clamps=d.streamer.clamps, pos_ned_m=sp.pos_ned_m)
            last_clamps = d.streamer.clamps
            next_t += period
            if next_t < now:
                d.gaps.overruns += 1
                next_t = now + period
            await self.link.sleep_vehicle(max(next_t - d.t, 0.0))

    async def _transit(self) -> None:
        d = self.d
        here = np.asarray(self.link.state.position_ned_m[:2])
        start = start_node_ne_m(d.assets, here)
        self.to(S.TRANSIT, f"flying to the first node ({start[0]:.1f}, {start[1]:.1f}) m")
        self._push_line(here, start, start_s=d.t, clear=True)
        d.session.set_node(0, start)

    def _push_line(
        self, a: Any, b: Any, start_s: float | None = None, clear: bool = False
    ) -> tuple[int, float]:
        d, e = self.d, self.cfg.energy
        seg = LineSegment(a, b, self.down, e.return_speed_m_s, e.return_accel_m_s2)
        if clear:
            d.streamer.clear()
        idx, t0 = d.streamer.push(seg, start_s=start_s)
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
        self.search_t0 = d.streamer.end_s
        while True:
            stop = self._stop_reason()
            if stop is not None:
                self.return_reason = stop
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
        """Plan in the worker thread until the deadline; commit, or fly the brake fallback."""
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
            fut.add_done_callback(lambda f: f.exception())  # the late answer is discarded
            self._fallback(ctx, "planner missed the deadline")
            return
        self.planner_wall_s.append(loop.time() - t_wall)
        try:
            action = int(fut.result())
            d.refresh_energy()
            decision = d.session.commit(ctx, action, d.streamer.end_s)
        except StaleDecisionError as exc:
            self._fallback(ctx, str(exc))
            return
        except Exception as exc:  # a planner bug: the search cannot go on safely
            self.planner_errors += 1
            d.event("planner_error", error=f"{type(exc).__name__}: {exc}")
            self._fallback(ctx, f"planner error: {exc}")
            if self.planner_errors >= 3:
                d.stop_requested.set()
                self.return_reason = (MissionOutcome.FAILED, f"planner failed 3 times: {exc}")
            return
        idx, t0 = self._push_edge(decision.edge_id, decision.start_ne_m)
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
            plan_ms=1000 * self.planner_wall_s[-1],
            spent_j=d.monitor.spent_j,
            measured_j=d.monitor.measured_j,
            committed_j=d.monitor.committed_j,
        )

    def _fallback(self, ctx: PlanningContext, why: str) -> None:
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
        d = self.d
        outcome, why = self.return_reason or (MissionOutcome.COMPLETED, "search over")
        if d.stop_requested.is_set() and self.return_reason is None:
            outcome, why = MissionOutcome.ABORTED_BY_OPERATOR, "stopped by the operator"
        self.return_reason = (outcome, why)
        self.to(S.RETURNING, why)
        d.event(
            "return",
            left_j=d.monitor.left_j,
            measured_j=d.monitor.measured_j,
            predicted_j=d.monitor.predicted_j,
            committed_j=d.monitor.committed_j,
        )
        if self.tail_vertex != 0:
            edge = d.session.brake_edge()
            decision = d.session.commit_edge(edge, d.streamer.end_s)
            self._push_edge(decision.edge_id, decision.start_ne_m)
        tail = d.streamer.tail
        end_ne = tail[2].end_ne_m if tail is not None else np.asarray(self.link.state.position_ned_m[:2])
        self._push_line(end_ne, d.monitor.home_ne_m)
        arrive = d.streamer.end_s
        d.streamer.push(HoldSegment(d.monitor.home_ne_m, self.down))
        await self.link.sleep_vehicle(max(arrive - d.t, 0.0))
        home = d.monitor.home_ne_m
        with contextlib.suppress(TimeoutError):
            await self.link.wait_until(
                lambda s: (
                    float(np.hypot(s.position_ned_m[0] - home[0], s.position_ned_m[1] - home[1]))
                    < HOME_TOLERANCE_M
                    and float(np.hypot(*s.velocity_ned_m_s[:2])) < SETTLED_SPEED_M_S
                ),
                d.wall_for(30.0),
                "settled over home",
            )
        d.refresh_energy()
        self.left_at_home_j = d.monitor.left_j
        d.event(
            "home",
            left_j=d.monitor.left_j,
            measured_j=d.monitor.measured_j,
            predicted_j=d.monitor.predicted_j,
            committed_j=d.monitor.committed_j,
            arrive_s=arrive,
        )

    async def _land_at_home(self) -> None:
        outcome, why = self.return_reason or (MissionOutcome.COMPLETED, "search over")
        await self._land(f"back home ({self.d.monitor.left_j:.0f} J left)")
        self.finish(outcome, why)

    async def _land_here(self, outcome: MissionOutcome, why: str) -> None:
        await self._land(why)
        self.finish(outcome, why)

    async def _land(self, why: str) -> None:
        """Land where the vehicle is, wait for touchdown, make sure it disarms (idempotent by state)."""
        d = self.d
        if d.sm.state not in (S.LANDING, S.DISARMING):
            self.to(S.LANDING, why)
            await self.link.land()
            await d.cancel("stream", "landing: the autopilot flies the descent")
        if d.sm.state is S.LANDING:
            await self.link.wait_until(
                lambda s: s.landed is True, d.wall_for(self.cfg.timeouts.land_s), "landed"
            )
            self.to(S.DISARMING, "landed")
        with contextlib.suppress(TimeoutError):
            await self.link.wait_until(lambda s: not s.armed, d.wall_for(5.0), "auto-disarm")
        if self.link.state.armed:
            await self.link.disarm()

    # ------------------------------------------------------------------ link loss
    async def _after_link_loss(self) -> str | None:
        d = self.d
        self.to(
            S.LINK_LOST,
            f"no vehicle heartbeat for {self.cfg.timeouts.heartbeat_s:g} s; planning and "
            "streaming stopped, the autopilot's failsafe flies the vehicle",
        )
        try:
            await asyncio.wait_for(d.link_back.wait(), self.cfg.timeouts.link_lost_give_up_s)
        except TimeoutError:
            self.finish(
                MissionOutcome.LINK_LOST, f"link not back after {self.cfg.timeouts.link_lost_give_up_s:g} s"
            )
            return None
        await asyncio.sleep(self.d.wall_for(1.0))  # let fresh telemetry arrive
        st = self.link.state
        d.refresh_energy()
        here = np.asarray(st.position_ned_m[:2])
        d.session.set_node(0, start_node_ne_m(d.assets, here))
        energy_left = d.session.valid_mask()[0].any()
        verdict = reassess(
            st.in_air,
            st.armed,
            d.monitor.battery_critical(st.battery_remaining_pct),
            bool(energy_left),
            self._stop_reason() is not None,
        )
        d.event(
            "reassess",
            verdict=verdict.value,
            in_air=st.in_air,
            armed=st.armed,
            mode=st.mode_name,
            battery_pct=st.battery_remaining_pct,
            left_j=d.monitor.left_j,
        )
        if verdict is Reassessment.ON_GROUND:
            self.to(S.DISARMING, "vehicle on the ground after the link came back")
            self.finish(
                MissionOutcome.LINK_LOST, f"vehicle on the ground ({st.mode_name}) after the link came back"
            )
            return None
        if verdict is Reassessment.LAND:
            await self._land_here(MissionOutcome.ABORTED_BATTERY_CRITICAL, "battery critical after link loss")
            return None
        self.to(S.STARTING_OFFBOARD, f"link back, vehicle in {st.mode_name}: {verdict.value}")
        if verdict is Reassessment.RETURN:
            self.return_reason = self._stop_reason() or self._no_valid_reason()
        return "resume" if verdict is Reassessment.RESUME else "return"
