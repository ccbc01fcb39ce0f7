"""After the airborne phase was interrupted: the link lost, or the vehicle out of our mode.

Link lost: wait (``timeouts.link_lost_give_up_s``) for LINK_BACK on the interrupt channel, then
re-assess (:func:`~companion.mission.core.state_machine.reassess`). Offboard lost: take the
vehicle back from a hold (an offboard-loss failsafe) ``MAX_RETAKES`` times at most; a return, a
landing or a pilot's mode is not fought: stand back until it has landed (outcome TAKEN_OVER).
Each returns the next airborne mode, or None when the mission is over.
"""

from __future__ import annotations

import asyncio
import enum

import numpy as np

from companion.mavlink.values import VehicleState
from companion.mission.core.assets import start_node_ne_m
from companion.mission.core.interrupts import Interrupt
from companion.mission.core.state_machine import (
    MissionOutcome,
    MissionState,
    ModeKind,
    Reassessment,
    classify_mode,
    reassess,
)
from companion.mission.flight.phases.context import FlightContext
from companion.mission.flight.phases.landing import Landing
from companion.mission.flight.phases.search import SearchPhase
from companion.mission.flight.stats import FlightStats

S = MissionState
MAX_RETAKES = 3  # offboard-loss failsafes the daemon recovers from before it stands back
FRESH_TELEMETRY_S = 1.0  # vehicle s to let telemetry arrive after the link is back


class AirborneMode(enum.Enum):
    """What the airborne phase flies: the whole search, the search resumed, or only the way home."""

    SEARCH = "search"
    RESUME = "resume"
    RETURN = "return"


class Recovery:
    """Link loss and offboard loss (see the module docstring)."""

    def __init__(self, ctx: FlightContext, search: SearchPhase, landing: Landing, stats: FlightStats) -> None:
        self.ctx = ctx
        self.search = search
        self.landing = landing
        self.stats = stats

    async def after_link_loss(self) -> AirborneMode | None:
        ctx = self.ctx
        timeouts = ctx.config.timeouts
        ctx.to(
            S.LINK_LOST,
            f"no vehicle heartbeat for {timeouts.heartbeat_s:g} s; planning and "
            "streaming stopped, the autopilot's failsafe flies the vehicle",
        )
        try:
            back = ctx.interrupts.wait_for((Interrupt.LINK_BACK,))
            await asyncio.wait_for(back, timeouts.link_lost_give_up_s)
        except TimeoutError:
            ctx.finish(MissionOutcome.LINK_LOST, f"link not back after {timeouts.link_lost_give_up_s:g} s")
            return None
        await asyncio.sleep(ctx.wall_for(FRESH_TELEMETRY_S))  # let fresh telemetry arrive
        return await self.resume_after(ctx.link.state, "link back", MissionOutcome.LINK_LOST)

    async def after_offboard_loss(self) -> AirborneMode | None:
        ctx = self.ctx
        st = ctx.link.state
        kind = classify_mode(st.mode_name)
        ctx.interrupts.withdraw(Interrupt.OFFBOARD_LOST)
        ctx.to(
            S.OFFBOARD_LOST,
            f"vehicle switched to {st.mode_name} ({kind.value}); planning and streaming stopped",
        )
        if kind is ModeKind.HOLD and self.stats.retakes < MAX_RETAKES:
            self.stats.retakes += 1
            why = f"retaking control from {st.mode_name} ({self.stats.retakes} of {MAX_RETAKES})"
            return await self.resume_after(st, why, MissionOutcome.TAKEN_OVER)
        await self._stand_back(st.mode_name, kind)
        return None

    async def _stand_back(self, mode: str, kind: ModeKind) -> None:
        ctx = self.ctx
        who = "the autopilot" if kind is ModeKind.RETURN_OR_LAND else "the pilot / ground station"
        try:
            await ctx.link.wait_until(
                lambda s: s.landed is True and not s.armed,
                ctx.wall_for(ctx.config.timeouts.land_s),
                "landed and disarmed",
            )
        except TimeoutError:
            ctx.finish(
                MissionOutcome.TAKEN_OVER, f"{who} took control ({mode}); still flying, the daemon stops"
            )
            return
        ctx.to(S.DISARMING, f"landed and disarmed by {who}")
        ctx.finish(MissionOutcome.TAKEN_OVER, f"{who} took control ({mode}) and landed the vehicle")

    async def resume_after(self, st: VehicleState, why: str,
                           on_ground: MissionOutcome) -> AirborneMode | None:
        """Re-assess and continue: the next airborne mode, or None (mission over)."""
        ctx = self.ctx
        verdict = self.reassess(st)
        if verdict is Reassessment.ON_GROUND:
            ctx.to(S.DISARMING, f"{why}: vehicle on the ground")
            ctx.finish(on_ground, f"{why}: vehicle on the ground ({st.mode_name})")
            return None
        if verdict is Reassessment.LAND:
            await self.landing.land_and_finish(
                MissionOutcome.ABORTED_BATTERY_CRITICAL, f"{why}: battery critical"
            )
            return None
        ctx.to(S.STARTING_OFFBOARD, f"{why}, vehicle in {st.mode_name}: {verdict.value}")
        return AirborneMode.RESUME if verdict is Reassessment.RESUME else AirborneMode.RETURN

    def reassess(self, st: VehicleState) -> Reassessment:
        """What the vehicle's state and the budget allow now (the search resumes from the nearest node)."""
        ctx = self.ctx
        core = ctx.core
        ctx.refresh_energy()
        core.session.set_node(0, start_node_ne_m(core.assets, np.asarray(st.position_ned_m[:2])))
        energy_left = bool(core.session.valid_mask()[0].any())
        verdict = reassess(
            st.in_air,
            st.armed,
            core.monitor.battery_critical(st.battery_remaining_pct),
            energy_left,
            self.search.stop_reason() is not None,
        )
        ctx.event(
            "reassess",
            verdict=verdict.value,
            in_air=st.in_air,
            armed=st.armed,
            mode=st.mode_name,
            battery_pct=st.battery_remaining_pct,
            left_j=core.monitor.left_j,
        )
        return verdict
