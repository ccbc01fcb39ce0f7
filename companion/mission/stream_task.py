"""The setpoint stream task: one setpoint every 1 / rate_hz of vehicle time, on an absolute schedule.

The I/O edge around :class:`~companion.mission.streamer.SetpointStreamer`: read the vehicle
clock, take the setpoint for that instant, send it (non-blocking), sleep to the next slot of the
schedule. A slot that is already past (the process was held up) is not caught up with a burst:
the schedule restarts from now and the overrun is counted in :class:`GapStats`. Used by the
flight and by ``benchmarks/stream.py`` (the same code is measured as flown).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from companion.mission.streamer import GapStats, Setpoint, SetpointStreamer


async def stream_setpoints(link: Any, streamer: SetpointStreamer, gaps: GapStats, rate_hz: float,
                           on_sent: Callable[[float, Setpoint], None] | None = None) -> None:
    """Stream until cancelled. link: a MavlinkLink (vehicle_time_s, sleep_vehicle, send_setpoint);
    on_sent(t_vehicle_s, setpoint) is called after every send."""
    period = 1.0 / rate_hz
    gaps.start_run()
    next_t = link.vehicle_time_s()
    while True:
        now = link.vehicle_time_s()
        sp = streamer.setpoint_at(now)
        link.send_setpoint(sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2, sp.yaw_rad)
        gaps.sent_at(now)
        if on_sent is not None:
            on_sent(now, sp)
        next_t += period
        if next_t < now:
            gaps.overruns += 1
            next_t = now + period
        await link.sleep_vehicle(max(next_t - link.vehicle_time_s(), 0.0))
