"""The vehicle's side of a real loopback MAVLink link, for the setpoint-stream tests (thread and process):
a non-blocking UDP socket, its own codec (signed when given a key) and a vehicle clock from time_boot_ms."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import time

from companion.mavlink import MavlinkLink
from companion.mavlink.codec import MavlinkCodec, mavlink2
from companion.mavlink.values import LinkCounters

PX4_OFFBOARD = 6 << 16  # HEARTBEAT custom_mode of PX4's OFFBOARD main mode


def loopback_socket() -> socket.socket:
    """A non-blocking UDP socket on 127.0.0.1 with room for a burst of datagrams."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    return s


def drain(sock: socket.socket) -> list[bytes]:
    """Every datagram waiting on a non-blocking socket, in arrival order."""
    out = []
    with contextlib.suppress(BlockingIOError):
        while True:
            out.append(sock.recvfrom(65535)[0])
    return out


class LoopbackVehicle:
    """A PX4 vehicle (system 1) talking to the link listening on 127.0.0.1:link_port."""

    def __init__(self, link_port: int, key: bytes | None = None) -> None:
        self.port = link_port
        self.sock = loopback_socket()
        self.codec = MavlinkCodec(1, 1, LinkCounters(), key)
        self.t0 = time.monotonic()

    def tell(self, msg: object) -> None:
        self.sock.sendto(self.codec.encode(msg), ("127.0.0.1", self.port))

    def stamp_ms(self) -> int:
        """time_boot_ms of the vehicle's clock, in step with the wall clock."""
        return 100_000 + int((time.monotonic() - self.t0) * 1e3)

    async def introduce(self, link: MavlinkLink) -> None:
        """A HEARTBEAT in offboard, then 20 stamps 20 ms apart: the link's vehicle clock has stamps
        (and a rate) before a stream starts."""
        self.tell(mavlink2.MAVLink_heartbeat_message(2, 12, 129, PX4_OFFBOARD, 4, 3))
        await link.wait_vehicle(3.0)
        for _ in range(20):
            self.tell(mavlink2.MAVLink_attitude_message(self.stamp_ms(), 0, 0, 0, 0, 0, 0))
            await asyncio.sleep(0.02)

    def frames(self) -> list[bytes]:
        """The datagrams the link sent the vehicle since the last call."""
        return drain(self.sock)

    def close(self) -> None:
        self.sock.close()
