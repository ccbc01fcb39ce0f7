"""MavlinkLink over byte streams: a real TCP socket and a real serial line (a pseudo-terminal).

The vehicle here is a minimal MAVLink double written with pymavlink's codec: it sends
HEARTBEAT and ATTITUDE, acknowledges every COMMAND_LONG, and records what it receives.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
from collections.abc import Callable
from typing import Any

import pytest

from companion.mavlink import Autopilot, MavlinkLink
from companion.mavlink.codec import MavlinkCodec, mavlink2
from companion.mavlink.values import LinkCounters
from tests.conftest import free_port

pytestmark = pytest.mark.integration


class StreamVehicle:
    """An ArduPilot-flavoured vehicle double speaking MAVLink over any byte stream."""

    def __init__(self) -> None:
        self.codec = MavlinkCodec(1, 1, LinkCounters())
        self.received: list[Any] = []
        self.t_ms = 0

    def telemetry(self) -> bytes:
        self.t_ms += 50
        hb = mavlink2.MAVLink_heartbeat_message(2, 3, 1, 4, 3, 3)  # quadrotor, ArduPilot, GUIDED
        att = mavlink2.MAVLink_attitude_message(self.t_ms, 0, 0, 0.5, 0, 0, 0)
        return self.codec.encode(hb) + self.codec.encode(att)

    def feed(self, data: bytes) -> bytes:
        """Bytes from the link in; replies (COMMAND_ACKs) out."""
        out = b""
        for msg in self.codec.decode(data, datagram=False):
            self.received.append(msg)
            if msg.get_type() == "COMMAND_LONG":
                ack = mavlink2.MAVLink_command_ack_message(msg.command, 0, 0, 0, msg.get_srcSystem(),
                                                           msg.get_srcComponent())
                out += self.codec.encode(ack)
        return out

    def types_from(self, system: int) -> set[str]:
        return {m.get_type() for m in self.received if m.get_srcSystem() == system}


async def _until(check: Callable[[], bool], timeout_s: float) -> None:
    async def poll() -> None:
        while not check():
            await asyncio.sleep(0.01)

    await asyncio.wait_for(poll(), timeout_s)


def test_tcp_link_flies_commands_and_reconnects_after_the_peer_hangs_up() -> None:
    port = free_port(socket.SOCK_STREAM)
    vehicle = StreamVehicle()
    connections: list[asyncio.StreamWriter] = []

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        connections.append(writer)

        async def talk() -> None:
            while not writer.is_closing():
                writer.write(vehicle.telemetry())
                await asyncio.sleep(0.05)

        talker = asyncio.create_task(talk())
        try:
            while data := await reader.read(4096):
                writer.write(vehicle.feed(data))
        finally:
            talker.cancel()

    async def go() -> None:
        server = await asyncio.start_server(serve, "127.0.0.1", port)
        try:
            async with await MavlinkLink.open(f"tcp:127.0.0.1:{port}") as link:
                await link.wait_vehicle(timeout_s=5.0)
                assert link.autopilot is Autopilot.ARDUPILOT and link.state.mode_name == "GUIDED"
                await link.arm()
                await _until(lambda: {"HEARTBEAT", "COMMAND_LONG"} <= vehicle.types_from(245), 3.0)
                connections[0].close()  # the autopilot end hangs up; the server keeps listening
                await _until(lambda: link.counters.transport_reopens == 1, 5.0)
                await link.disarm()  # works over the new connection
                assert link.counters.transport_losses == 1 and len(connections) == 2
                assert link.connected and link.counters.bad_data == 0
        finally:
            server.close()
            for w in connections:
                w.close()
            await server.wait_closed()

    asyncio.run(go())


def test_serial_link_over_a_pseudo_terminal() -> None:
    master, slave = os.openpty()
    device = os.ttyname(slave)
    vehicle = StreamVehicle()
    os.set_blocking(master, False)

    async def go() -> None:
        loop = asyncio.get_running_loop()

        def readable() -> None:
            with contextlib.suppress(BlockingIOError):
                os.write(master, vehicle.feed(os.read(master, 4096)))

        loop.add_reader(master, readable)
        try:
            async with await MavlinkLink.open(f"{device},57600") as link:
                frames = vehicle.telemetry()
                os.write(master, frames[:5])  # a frame split across reads reassembles
                await asyncio.sleep(0.05)
                os.write(master, frames[5:])
                await link.wait_vehicle(timeout_s=5.0)
                await link.command_long(mavlink2.MAV_CMD_REQUEST_MESSAGE, 148.0)
                await _until(lambda: "HEARTBEAT" in vehicle.types_from(245), 3.0)
                assert link.state.yaw_rad == pytest.approx(0.5) and link.counters.bad_data == 0
        finally:
            loop.remove_reader(master)

    try:
        asyncio.run(go())
    finally:
        os.close(master)
        os.close(slave)


def test_serial_device_that_goes_away_is_retried_and_the_link_still_closes_cleanly() -> None:
    master, slave = os.openpty()
    device = os.ttyname(slave)

    async def go() -> None:
        link = await MavlinkLink.open(device)
        os.close(master)  # unplugged: the line hangs up
        os.close(slave)
        await _until(lambda: link.counters.transport_losses == 1, 3.0)
        assert not link.send(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        await link.close()
        await link.close()  # idempotent
        assert link.closed

    asyncio.run(go())
