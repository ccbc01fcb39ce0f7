"""Landing: where the vehicle is (home, or anywhere on a critical battery), touchdown, disarm, and the
battery reading that covers it."""

from __future__ import annotations

import contextlib

from companion.mission.core.state_machine import MissionOutcome, MissionState
from companion.mission.flight.phases.context import FlightContext
from companion.mission.flight.stats import FlightStats

S = MissionState
TOUCHDOWN_READING_S = 1.0  # vehicle s after the disarm: BATTERY_STATUS (2 Hz) has counted the landing
DISARM_WAIT_S = 5.0  # vehicle s to wait for the autopilot's own disarm before commanding it


class Landing:
    """Land, wait for touchdown, make sure it disarms (idempotent by state), record what is left."""

    def __init__(self, ctx: FlightContext, stats: FlightStats) -> None:
        self.ctx = ctx
        self.stats = stats

    async def land_and_finish(self, outcome: MissionOutcome, why: str, land_why: str | None = None) -> None:
        """Land (the LANDING transition says land_why, default why), then end the mission with outcome."""
        await self.land(why if land_why is None else land_why)
        self.ctx.finish(outcome, why)

    async def land(self, why: str) -> None:
        ctx, link = self.ctx, self.ctx.link
        sm = ctx.core.sm
        if sm.state not in (S.LANDING, S.DISARMING):
            ctx.to(S.LANDING, why)
            await link.land()
            await ctx.tasks.cancel("stream", "landing: the autopilot flies the descent")
        if sm.state is S.LANDING:
            land_s = ctx.wall_for(ctx.config.timeouts.land_s)
            await link.wait_until(lambda s: s.landed is True, land_s, "landed")
            ctx.to(S.DISARMING, "landed")
        with contextlib.suppress(TimeoutError):
            await link.wait_until(lambda s: not s.armed, ctx.wall_for(DISARM_WAIT_S), "auto-disarm")
        if link.state.armed:
            await link.disarm()
        await link.sleep_vehicle(TOUCHDOWN_READING_S)  # a battery reading that covers the landing
        ctx.refresh_energy()
        monitor = ctx.core.monitor
        self.stats.left_on_ground_j = monitor.left_j
        ctx.event("touchdown", reserve_held=monitor.reserve_ok_on_ground(), **ctx.energy_fields())
