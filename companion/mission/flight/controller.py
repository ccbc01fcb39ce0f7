"""The flight: preflight -> arm -> takeoff -> setpoint stream + offboard -> transit -> search -> return
-> land -> disarm, with the detours for link loss, battery critical, the vehicle leaving our mode
and the operator's stops.

:class:`FlightController` is given the mission core, the link (``vehicle_link.VehicleLink``),
the planner (``phases.search.PlannerCall``), the streamer and the interrupt channel (in a
``phases.context.FlightContext``) and delegates each stretch to a phase object
(:mod:`companion.mission.flight.phases`). The airborne part runs as one task (``airborne``),
supervised: the first of LINK_LOST, OFFBOARD_LOST, BATTERY_CRITICAL or FORCED_STOP raised on the
interrupt channel cancels it with that reason (stopping planning and streaming at once) and the
controller decides what follows (``phases.recovery``: re-assessment after a reconnection, taking
back a hold; landing where it is on a critical battery; a hold on a forced stop). OPERATOR_STOP
does not interrupt: the search reads it and ends, and the vehicle returns home and lands.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Coroutine
from typing import Any

from companion.mavlink.values import VehicleState
from companion.mission.core.interrupts import AIRBORNE_STOPS, Interrupt
from companion.mission.core.state_machine import MissionOutcome, MissionState, preflight_problems
from companion.mission.flight.phases.context import EventLog, FlightContext
from companion.mission.flight.phases.landing import Landing
from companion.mission.flight.phases.offboard import StartOffboard
from companion.mission.flight.phases.recovery import AirborneMode, Recovery
from companion.mission.flight.phases.return_home import ReturnHome
from companion.mission.flight.phases.search import PlannerCall, Reason, SearchPhase
from companion.mission.flight.phases.takeoff import GeofenceUpload, Takeoff
from companion.mission.flight.segments import SegmentSchedule
from companion.mission.flight.stats import FlightStats
from companion.mission.flight.streamer import GapStats, SetpointStreamer
from companion.mission.flight.vehicle_link import FenceClient, VehicleLink

S = MissionState
log = logging.getLogger("companion.mission")
TELEMETRY_HZ = {
    "LOCAL_POSITION_NED": 20.0,
    "ATTITUDE": 5.0,
    "EXTENDED_SYS_STATE": 4.0,
    "SYS_STATUS": 2.0,
    "BATTERY_STATUS": 2.0,
    "HOME_POSITION": 0.5,
    "GLOBAL_POSITION_INT": 2.0,
}


class FlightController:
    """Drives one mission's vehicle (see the module docstring).

    Args:
        ctx: link, core, config, event log, task owner, interrupt channel.
        ask: starts the planner on a planning context (the future of its action).
        streamer / gaps: the setpoint streamer and the stream's period statistics.
        fence: the mission-protocol client for the geofence upload (None: none uploaded).
        connection: the link's URL (named in the PREFLIGHT transition).
        on_vehicle: called once the vehicle has answered (before anything is asked of it).
    """

    def __init__(self, ctx: FlightContext, ask: PlannerCall, streamer: SetpointStreamer, gaps: GapStats,
                 fence: FenceClient | None = None, connection: str = "",
                 on_vehicle: Callable[[], object] | None = None) -> None:
        self.ctx = ctx
        self.connection = connection
        self.on_vehicle = on_vehicle
        core = ctx.core
        self.stats = FlightStats()
        self.schedule = SegmentSchedule(streamer, core.intake, core.monitor, core.session,
                                        ctx.config.energy, ctx.down_m)
        self.geofence = GeofenceUpload(ctx, fence)
        self.takeoff = Takeoff(ctx)
        self.offboard = StartOffboard(ctx, self.schedule, streamer, gaps)
        self.search = SearchPhase(ctx, self.schedule, ask, self.stats)
        self.return_home = ReturnHome(ctx, self.schedule, self.stats)
        self.landing = Landing(ctx, self.stats)
        self.recovery = Recovery(ctx, self.search, self.landing, self.stats)
        self.return_reason: Reason | None = None

    # ------------------------------------------------------------------ top level
    async def fly(self) -> None:
        ctx, link = self.ctx, self.ctx.link
        await link.wait_vehicle(ctx.config.timeouts.discovery_s)
        if self.on_vehicle is not None:
            self.on_vehicle()
        autopilot = link.autopilot.value if link.autopilot is not None else None
        ctx.to(S.PREFLIGHT, f"{autopilot} vehicle {link.target_system} on {self.connection}")
        await link.request_telemetry(TELEMETRY_HZ)
        st = await self.takeoff.telemetry_ready()
        if st.armed and st.in_air:
            await self.take_over(st)
            mode = AirborneMode.RESUME
        else:
            if not await self._preflight(st):
                return
            await self.takeoff.arm_and_climb()
            mode = AirborneMode.SEARCH
        await self._airborne_loop(mode)

    async def take_over(self, st: VehicleState) -> None:
        """A vehicle already flying (a resumed mission): its energy from now, and the geofence too (a
        refused upload is logged; the vehicle is flown on, not left to its failsafe)."""
        ctx = self.ctx
        ctx.core.start_energy(st.battery_consumed_j)
        ctx.to(S.STARTING_OFFBOARD, "vehicle already flying: taken over where it is")
        problem = await self.geofence.run()
        if problem is not None:
            log.warning("geofence not set on the autopilot (vehicle already flying): %s", problem)
            ctx.event("geofence", uploaded=False, error=problem)

    async def _preflight(self, st: VehicleState) -> bool:
        """The preflight checks and the geofence; False (mission finished) when it must not take off."""
        ctx = self.ctx
        problems = preflight_problems(
            autopilot_known=ctx.link.autopilot is not None,
            battery_pct=st.battery_remaining_pct,
            critical_pct=ctx.config.energy.battery_critical_pct,
            landed_state_known=st.landed is not None,
            home_set=st.home_set,
        )
        if problems:
            ctx.finish(MissionOutcome.PREFLIGHT_FAILED, "; ".join(problems))
            return False
        if ctx.interrupts.is_raised(Interrupt.OPERATOR_STOP):
            ctx.finish(MissionOutcome.ABORTED_BY_OPERATOR, "stopped by the operator before takeoff")
            return False
        problem = await self.geofence.run()
        if problem is not None:
            ctx.finish(MissionOutcome.PREFLIGHT_FAILED,
                       f"geofence not set on the autopilot, vehicle not armed: {problem}")
            return False
        return True

    async def _airborne_loop(self, mode: AirborneMode) -> None:
        """Run airborne phases until the mission ends, handling the interrupts that stop them."""
        ctx = self.ctx
        while ctx.core.sm.outcome is None:
            why = await self.supervised(self._airborne(mode))
            if why is None:
                return
            if why is Interrupt.BATTERY_CRITICAL:
                await self.landing.land_and_finish(
                    MissionOutcome.ABORTED_BATTERY_CRITICAL,
                    f"battery at {ctx.link.state.battery_remaining_pct} %",
                )
                return
            if why is Interrupt.FORCED_STOP:
                await self._forced_stop()
                return
            if why is Interrupt.OFFBOARD_LOST:
                next_mode = await self.recovery.after_offboard_loss()
            else:
                next_mode = await self.recovery.after_link_loss()
            if next_mode is None:
                return
            if next_mode is AirborneMode.RETURN:
                self.return_reason = self.search.stop_reason() or self.search.no_valid_reason()
            mode = next_mode

    async def _forced_stop(self) -> None:
        """Second SIGINT: stop at once -- hold where it is, or let the autopilot finish a landing."""
        ctx = self.ctx
        if ctx.core.sm.state in (S.LANDING, S.DISARMING):
            ctx.finish(
                MissionOutcome.ABORTED_BY_OPERATOR,
                "forced stop during the landing: the autopilot completes it",
            )
            return
        held = await hold_vehicle(ctx.link, ctx.event, "forced stop")
        ctx.finish(
            MissionOutcome.ABORTED_BY_OPERATOR,
            "forced stop (second SIGINT): " + ("vehicle told to hold" if held else "hold command failed"),
        )

    async def supervised(self, coro: Coroutine[Any, Any, None]) -> Interrupt | None:
        """Run the airborne coroutine as the ``airborne`` task; None when it ended, or the interrupt
        that cancelled it (the ``stream`` task is cancelled with it)."""
        ctx = self.ctx
        task = ctx.tasks.spawn(coro, "airborne")
        watch = asyncio.ensure_future(ctx.interrupts.wait_for(AIRBORNE_STOPS))
        try:
            done, _ = await asyncio.wait({task, watch}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            watch.cancel()
        if task in done:
            task.result()  # re-raise its error
            return None
        why = watch.result()
        await ctx.tasks.cancel("airborne", f"airborne phase stopped: {why.value}")
        await ctx.tasks.cancel("stream", f"stream stopped: {why.value}")
        return why

    # ------------------------------------------------------------------ airborne phases
    async def _airborne(self, mode: AirborneMode) -> None:
        await self.offboard.run()
        if mode is not AirborneMode.RETURN:
            await self.search.transit()
            self.return_reason = await self.search.run(self.return_reason)
        outcome, why = self._homeward_reason()
        await self.return_home.run(why)
        land_why = f"back home ({self.ctx.core.monitor.left_j:.0f} J left)"
        await self.landing.land_and_finish(outcome, why, land_why)

    def _homeward_reason(self) -> Reason:
        """Why the vehicle goes home (kept for the landing's outcome)."""
        reason = self.return_reason or (MissionOutcome.COMPLETED, "search over")
        if self.return_reason is None and self.ctx.interrupts.is_raised(Interrupt.OPERATOR_STOP):
            reason = (MissionOutcome.ABORTED_BY_OPERATOR, "stopped by the operator")
        self.return_reason = reason
        return reason


async def hold_vehicle(link: VehicleLink, event: EventLog, why: str, timeout_s: float = 2.0) -> bool:
    """Best effort: tell the autopilot to hold position (PX4 AUTO.LOITER, ArduPilot BRAKE); logged."""
    try:
        await asyncio.wait_for(link.hold(), timeout_s)
    except Exception as exc:  # CommandError, timeout, link down: logged, nothing else to do
        event("hold", why=why, ok=False, error=str(exc))
        return False
    event("hold", why=why, ok=True)
    return True
