"""Starting (and restarting) offboard control: a hover at the vehicle's position, the setpoint stream,
the autopilot's offboard mode."""

from __future__ import annotations

from companion.mission.core.interrupts import Interrupt
from companion.mission.core.state_machine import MissionState, ModeKind, classify_mode
from companion.mission.flight.phases.context import FlightContext
from companion.mission.flight.segments import SegmentSchedule
from companion.mission.flight.stream_task import stream_setpoints
from companion.mission.flight.streamer import GapStats, Setpoint, SetpointStreamer

S = MissionState
STREAM_WARMUP_S = 0.3  # setpoints streamed (vehicle s) before asking for offboard
CLAMP_LOG_EVERY = 50  # geofence clamps of the stream logged as one event per this many


class StartOffboard:
    """Hover where the vehicle is, start the ``stream`` task, ask for offboard and wait for it.

    Args: ctx; schedule: the segment schedule; streamer / gaps: what the stream task sends from and
    counts into.
    """

    def __init__(self, ctx: FlightContext, schedule: SegmentSchedule, streamer: SetpointStreamer,
                 gaps: GapStats) -> None:
        self.ctx = ctx
        self.schedule = schedule
        self.streamer = streamer
        self.gaps = gaps

    async def run(self) -> None:
        ctx, link = self.ctx, self.ctx.link
        if ctx.core.sm.state is not S.STARTING_OFFBOARD:
            ctx.to(S.STARTING_OFFBOARD, "at altitude; starting the setpoint stream")
        self.schedule.hold_from(link.state.position_ned_m[:2], ctx.t)
        ctx.tasks.spawn(self.stream(), "stream")
        await link.sleep_vehicle(STREAM_WARMUP_S)
        await link.start_offboard()
        await link.wait_until(
            lambda s: classify_mode(s.mode_name) is ModeKind.OURS, ctx.wall_for(3.0) + 1.0, "offboard mode"
        )
        # ours again: an older interrupt (e.g. raised while the link was failing) is void
        ctx.interrupts.withdraw(Interrupt.OFFBOARD_LOST)

    async def stream(self) -> None:
        """The setpoint stream (``stream_task``); geofence clamps are logged now and then."""
        streamer, event = self.streamer, self.ctx.event

        def sent(t_s: float, sp: Setpoint) -> None:
            if sp.clamped and streamer.clamps % CLAMP_LOG_EVERY == 1:
                event("geofence", clamps=streamer.clamps, pos_ned_m=sp.pos_ned_m)

        await stream_setpoints(self.ctx.link, streamer, self.gaps, self.ctx.config.stream.rate_hz, sent)
