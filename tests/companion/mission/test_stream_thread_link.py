"""The stream's sender thread and the event loop sending on one real link at once (loopback UDP, a tlog):
every frame arrives whole, in sequence-number order, once, and the tlog holds each exactly once."""

from __future__ import annotations

import asyncio
import contextlib
from pathlib import Path

import numpy as np
import pytest

from companion.mavlink import MavlinkLink
from companion.mavlink.codec import MavlinkCodec, mavlink2
from companion.mavlink.values import LinkCounters
from companion.mission.core.trajectory import LineSegment
from companion.mission.flight.stream_task import stream_setpoints
from companion.mission.flight.streamer import GapStats, Geofence, SetpointStreamer
from tests.companion.mission.loopback_vehicle import LoopbackVehicle
from tests.conftest import free_port

pytestmark = pytest.mark.integration


async def _scenario(tlog: Path) -> tuple[MavlinkLink, GapStats, list[bytes]]:
    port = free_port()
    link = await MavlinkLink.open(f"udpin:127.0.0.1:{port}", tlog_path=tlog, heartbeat_timeout_s=5.0)
    vehicle = LoopbackVehicle(port)
    try:
        await vehicle.introduce(link)
        streamer = SetpointStreamer(Geofence((-1e3, -1e3), (1e3, 1e3)))
        streamer.push(LineSegment((0.0, 0.0), (20.0, 0.0), -5.0, 3.0, 2.0), start_s=link.vehicle_time_s())
        gaps = GapStats()
        task = asyncio.ensure_future(stream_setpoints(link, streamer, gaps, 50.0, process=False))
        for k in range(300):  # meanwhile the loop sends and receives too
            link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
            if k % 3 == 0:
                vehicle.tell(mavlink2.MAVLink_attitude_message(vehicle.stamp_ms(), 0, 0, 0, 0, 0, 0))
            await asyncio.sleep(0.002 if k % 2 else 0)
        while gaps.sent < 10:
            await asyncio.sleep(0.01)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        await asyncio.sleep(0.05)
        return link, gaps, vehicle.frames()
    finally:
        await link.close()
        vehicle.close()


def test_thread_and_loop_share_the_link_frame_by_frame(tmp_path: Path) -> None:
    tlog = tmp_path / "flight.tlog"
    link, gaps, frames = asyncio.run(_scenario(tlog))
    decoder = MavlinkCodec(1, 1, LinkCounters())
    msgs = [m for f in frames for m in decoder.decode(f)]
    c = link.counters  # our first HEARTBEAT went out before the vehicle's address was known: not sent
    assert decoder.counters.bad_data == 0 and len(msgs) == len(frames) == c.sent - c.send_errors
    seqs = np.array([m.get_seq() for m in msgs])
    assert np.all(np.diff(seqs) % 256 == 1)  # one encoder, one order: no frame lost, doubled or swapped
    setpoints = [m for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert len(setpoints) == link.counters.setpoints == gaps.sent
    assert sum(m.get_type() == "HEARTBEAT" for m in msgs) >= 300

    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    ours = []
    while (m := log.recv_match()) is not None:
        if m.get_srcSystem() == 245:
            ours.append(m.get_seq())
    assert len(ours) == c.sent and ours[c.send_errors:] == list(seqs)  # each frame once, in the order sent
