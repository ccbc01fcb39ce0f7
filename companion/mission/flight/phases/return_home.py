"""The return home: a brake primitive (unless already at hover), a straight line home at the return
speed, then a hover over home until the vehicle has settled."""

from __future__ import annotations

import contextlib
import math

import numpy as np

from companion.mavlink.values import VehicleState
from companion.mission.core.state_machine import MissionState
from companion.mission.flight.phases.context import FlightContext
from companion.mission.flight.segments import SegmentSchedule
from companion.mission.flight.stats import FlightStats

S = MissionState
HOME_TOLERANCE_M = 2.0  # close enough to home to land ...
SETTLED_SPEED_M_S = 0.5  # ... and slow enough
SETTLE_TIMEOUT_S = 30.0  # vehicle s to wait for it to settle over home


class ReturnHome:
    """Fly home and settle over it (see the module docstring)."""

    def __init__(self, ctx: FlightContext, schedule: SegmentSchedule, stats: FlightStats) -> None:
        self.ctx = ctx
        self.schedule = schedule
        self.stats = stats

    async def run(self, why: str) -> None:
        ctx, schedule = self.ctx, self.schedule
        monitor = ctx.core.monitor
        ctx.to(S.RETURNING, why)
        ctx.event("return", **ctx.energy_fields())
        if schedule.tail_vertex != 0:
            schedule.commit_edge(ctx.core.session.brake_edge())
        tail = schedule.tail
        end_ne = tail[2].end_ne_m if tail is not None else np.asarray(ctx.link.state.position_ned_m[:2])
        # After control was taken back the stream holds where the vehicle was, open-ended: the
        # line home starts now instead of after it (as the transit after a resume does).
        open_ended = not math.isfinite(schedule.end_s)
        schedule.line(end_ne, monitor.home_ne_m, start_s=ctx.t if open_ended else None, replace=open_ended)
        arrive = schedule.end_s
        schedule.hold_at_end(monitor.home_ne_m)
        await ctx.link.sleep_vehicle(max(arrive - ctx.t, 0.0))
        await self._settle_home()
        ctx.refresh_energy()
        self.stats.left_at_home_j = monitor.left_j
        ctx.event("home", arrive_s=arrive, **ctx.energy_fields())

    async def _settle_home(self) -> None:
        home = self.ctx.core.monitor.home_ne_m

        def settled(s: VehicleState) -> bool:
            off = float(np.hypot(s.position_ned_m[0] - home[0], s.position_ned_m[1] - home[1]))
            return off < HOME_TOLERANCE_M and float(np.hypot(*s.velocity_ned_m_s[:2])) < SETTLED_SPEED_M_S

        with contextlib.suppress(TimeoutError):
            await self.ctx.link.wait_until(settled, self.ctx.wall_for(SETTLE_TIMEOUT_S), "settled over home")
