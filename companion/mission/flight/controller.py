"""The flight: preflight -> arm -> takeoff -> setpoint stream + offboard -> transit -> search -> return
-> land -> disarm, with the detours for link loss, battery critical and operator stop.

The airborne part runs as one task, supervised: a LOST link event, a battery-critical flag or
a forced stop cancels it with a reason (stopping planning and streaming at once) and the
controller decides what follows (:func:`~companion.mission.core.state_machine.reassess` after a
reconnection, landing where it is on a critical battery).

The search loop and the return home are in :mod:`companion.mission.flight.phases`.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

import numpy as np

from companion.mavlink.fence import FencePlanError, fence_action_param, local_origin, plan_fence
from companion.mavlink.mission_items import MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT32, MissionUploadError
from companion.mavlink.values import CommandError
from companion.mission.core.assets import start_node_ne_m
from companion.mission.core.state_machine import (
    MissionOutcome,
    MissionState,
    ModeKind,
    Reassessment,
    classify_mode,
    preflight_problems,
    reassess,
)
from companion.mission.core.trajectory import HoldSegment
from companion.mission.flight.phases import SearchPhases
from companion.mission.flight.stream_task import stream_setpoints
from companion.mission.flight.streamer import Setpoint

S = MissionState
MAV_CMD_DO_FENCE_ENABLE = 207
TELEMETRY_HZ = {
    "LOCAL_POSITION_NED": 20.0,
    "ATTITUDE": 5.0,
    "EXTENDED_SYS_STATE": 4.0,
    "SYS_STATUS": 2.0,
    "BATTERY_STATUS": 2.0,
    "HOME_POSITION": 0.5,
    "GLOBAL_POSITION_INT": 2.0,
}
STREAM_WARMUP_S = 0.3  # setpoints streamed (vehicle s) before asking for offboard
ALTITUDE_TOLERANCE_M = 1.0
MAX_RETAKES = 3  # offboard-loss failsafes the daemon recovers from before it stands back
TOUCHDOWN_READING_S = 1.0  # vehicle s after the disarm: BATTERY_STATUS (2 Hz) has counted the landing


class FlightController(SearchPhases):
    """Drives one daemon's vehicle (see the module docstring)."""

    # ------------------------------------------------------------------ top level
    async def fly(self) -> None:
        d = self.d
        await self.link.wait_vehicle(self.cfg.timeouts.discovery_s)
        if d.bridge is not None:
            d.bridge.warn_if_plaintext()
        self.to(
            S.PREFLIGHT, f"{self.link.autopilot.value} vehicle {self.link.target_system} on {d.connection}"
        )
        await self.link.request_telemetry(TELEMETRY_HZ)
        st = await self._telemetry_ready()
        if st.armed and st.in_air:
            d.monitor.start(st.battery_consumed_j, d.carried_j(st.battery_consumed_j))
            self.to(S.STARTING_OFFBOARD, "vehicle already flying: taken over where it is")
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
            problem = await self._upload_geofence()
            if problem:
                self.finish(MissionOutcome.PREFLIGHT_FAILED, problem)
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

    async def _upload_geofence(self) -> str:
        """Give the autopilot the search area as its fence (``geofence`` key); '' or the one-line problem."""
        d = self.d
        g = self.cfg.geofence
        client = d.mission_client
        if not g.enabled or client is None:
            return ""
        try:
            if client.home is None:
                await self.link.request_message("HOME_POSITION")
                await self.link.wait_until(lambda s: client.home is not None, 2.0, "HOME_POSITION")
            assert client.home is not None
            lat, lon, alt, home_ned = client.home
            plan = plan_fence(d.assets.grid, g.margin_m, (home_ned[0], home_ned[1]), d.assets.obstacles)
            origin = local_origin(lat, lon, alt, home_ned)
            autopilot = self.link.autopilot.value if self.link.autopilot is not None else ""
            name, value = fence_action_param(autopilot, g.action)
            px4 = autopilot == "px4"
            await client.set_param(name, value, bytewise=px4,
                                   param_type=MAV_PARAM_TYPE_INT32 if px4 else MAV_PARAM_TYPE_INT8)
            await client.upload_fence(plan.items(*origin))
            if not px4:
                await client.set_param("FENCE_ENABLE", 1, bytewise=False, param_type=MAV_PARAM_TYPE_INT8)
            await self.link.command_long(MAV_CMD_DO_FENCE_ENABLE, 1.0)
        except (MissionUploadError, FencePlanError, CommandError, TimeoutError) as exc:
            return f"geofence not set on the autopilot, vehicle not armed: {exc}"
        d.event(
            "geofence",
            uploaded=True,
            vertices_ne_m=[list(v) for v in plan.inclusion_ne_m],
            exclusions=len(plan.exclusions_ne_m),
            margin_m=g.margin_m,
            action=g.action,
            param=f"{name}={value}",
        )
        return ""

    async def _arm_and_take_off(self) -> None:
        d = self.d
        st = self.link.state
        self.to(S.ARMING, f"preflight ok: battery {st.battery_remaining_pct:.0f} %, home set")
        d.monitor.start(st.battery_consumed_j, d.carried_j(st.battery_consumed_j))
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
                await self._forced_stop()
                return
            next_mode = await (self._after_offboard_loss() if why == "offboard" else self._after_link_loss())
            if next_mode is None:
                return
            mode = next_mode

    async def _forced_stop(self) -> None:
        """Second SIGINT: stop at once -- hold where it is, or let the autopilot finish a landing."""
        if self.d.sm.state in (S.LANDING, S.DISARMING):
            self.finish(
                MissionOutcome.ABORTED_BY_OPERATOR,
                "forced stop during the landing: the autopilot completes it",
            )
            return
        held = await self.d.hold_vehicle("forced stop")
        self.finish(
            MissionOutcome.ABORTED_BY_OPERATOR,
            "forced stop (second SIGINT): " + ("vehicle told to hold" if held else "hold command failed"),
        )

    async def _supervised(self, coro: Any) -> str:
        """Run the airborne coroutine; "done", or why it was cancelled: link, offboard, battery, force."""
        d = self.d
        task = d.spawn(coro, "airborne")
        watch = {
            "link": d.link_lost,
            "offboard": d.offboard_lost,
            "battery": d.battery_critical,
            "force": d.force_requested,
        }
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
            lambda s: classify_mode(s.mode_name) is ModeKind.OURS, d.wall_for(3.0) + 1.0, "offboard mode"
        )
        d.offboard_lost.clear()  # ours again: an older flag (e.g. raised while the link was failing) is void

    async def _stream(self) -> None:
        """The setpoint stream (``stream_task``); geofence clamps are logged now and then."""
        d = self.d

        def sent(t_s: float, sp: Setpoint) -> None:
            if sp.clamped and d.streamer.clamps % 50 == 1:
                d.event("geofence", clamps=d.streamer.clamps, pos_ned_m=sp.pos_ned_m)

        await stream_setpoints(self.link, d.streamer, d.gaps, self.cfg.stream.rate_hz, sent)

    async def _transit(self) -> None:
        d = self.d
        here = np.asarray(self.link.state.position_ned_m[:2])
        start = start_node_ne_m(d.assets, here)
        self.to(S.TRANSIT, f"flying to the first node ({start[0]:.1f}, {start[1]:.1f}) m")
        self._push_line(here, start, start_s=d.t, clear=True)
        d.session.set_node(0, start)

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
        await self.link.sleep_vehicle(TOUCHDOWN_READING_S)  # a battery reading that covers the landing
        d.refresh_energy()
        self.left_on_ground_j = d.monitor.left_j
        d.event("touchdown", reserve_held=d.monitor.reserve_ok_on_ground(), **self._energy_fields())

    # ------------------------------------------------------------------ link loss
    async def _after_link_loss(self) -> str | None:
        """Wait for the link; re-assess; the next airborne mode ('resume' / 'return') or None (done)."""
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
        await asyncio.sleep(d.wall_for(1.0))  # let fresh telemetry arrive
        st = self.link.state
        return await self._resume_after(st, "link back", MissionOutcome.LINK_LOST)

    async def _after_offboard_loss(self) -> str | None:
        """The vehicle left our mode: take it back from a hold (an offboard-loss failsafe), a few times at
        most; a return, a landing or a pilot's mode is not fought: stand back until it has landed."""
        d = self.d
        st = self.link.state
        kind = classify_mode(st.mode_name)
        d.offboard_lost.clear()
        self.to(
            S.OFFBOARD_LOST,
            f"vehicle switched to {st.mode_name} ({kind.value}); planning and streaming stopped",
        )
        if kind is ModeKind.HOLD and self.retakes < MAX_RETAKES:
            self.retakes += 1
            why = f"retaking control from {st.mode_name} ({self.retakes} of {MAX_RETAKES})"
            return await self._resume_after(st, why, MissionOutcome.TAKEN_OVER)
        await self._stand_back(st.mode_name, kind)
        return None

    async def _stand_back(self, mode: str, kind: ModeKind) -> None:
        who = "the autopilot" if kind is ModeKind.RETURN_OR_LAND else "the pilot / ground station"
        try:
            await self.link.wait_until(
                lambda s: s.landed is True and not s.armed,
                self.d.wall_for(self.cfg.timeouts.land_s),
                "landed and disarmed",
            )
        except TimeoutError:
            self.finish(
                MissionOutcome.TAKEN_OVER, f"{who} took control ({mode}); still flying, the daemon stops"
            )
            return
        self.to(S.DISARMING, f"landed and disarmed by {who}")
        self.finish(MissionOutcome.TAKEN_OVER, f"{who} took control ({mode}) and landed the vehicle")

    async def _resume_after(self, st: Any, why: str, on_ground: MissionOutcome) -> str | None:
        """Re-assess and continue: the next airborne mode ('resume' / 'return'), or None (mission over)."""
        verdict = self._reassess(st)
        if verdict is Reassessment.ON_GROUND:
            self.to(S.DISARMING, f"{why}: vehicle on the ground")
            self.finish(on_ground, f"{why}: vehicle on the ground ({st.mode_name})")
            return None
        if verdict is Reassessment.LAND:
            await self._land_here(MissionOutcome.ABORTED_BATTERY_CRITICAL, f"{why}: battery critical")
            return None
        self.to(S.STARTING_OFFBOARD, f"{why}, vehicle in {st.mode_name}: {verdict.value}")
        if verdict is Reassessment.RETURN:
            self.return_reason = self._stop_reason() or self._no_valid_reason()
        return "resume" if verdict is Reassessment.RESUME else "return"

    def _reassess(self, st: Any) -> Reassessment:
        """What the vehicle's state and the budget allow now (the search resumes from the nearest node)."""
        d = self.d
        d.refresh_energy()
        d.session.set_node(0, start_node_ne_m(d.assets, np.asarray(st.position_ned_m[:2])))
        energy_left = bool(d.session.valid_mask()[0].any())
        verdict = reassess(
            st.in_air,
            st.armed,
            d.monitor.battery_critical(st.battery_remaining_pct),
            energy_left,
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
        return verdict
