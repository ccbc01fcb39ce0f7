"""Shared helpers: a pure simulation stepped by hand and a client-side MAVLink codec."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_stub.config import SitlConfig
from sitl_stub.simulation import Simulation

NAN = math.nan


class Client:
    """A ground station's MAVLink encoder/decoder (system 255), optionally signing."""

    def __init__(self, signing_key: bytes | None = None, system_id: int = 255) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=190)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = 1

    def pack(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def parse(self, frames: list[bytes]) -> list[Any]:
        out: list[Any] = []
        for f in frames:
            out.extend(m for m in (self.mav.parse_buffer(f) or []) if m.get_type() != "BAD_DATA")
        return out

    def command(self, command: int, *params: float, target: int = 1) -> bytes:
        p = [*params, *([0.0] * (7 - len(params)))]
        return self.pack(mavlink2.MAVLink_command_long_message(target, 1, command, 0, *p))


def sim(**kw: Any) -> Simulation:
    return Simulation(SitlConfig(**kw))


def run(s: Simulation, seconds: float) -> list[bytes]:
    """Step s for simulated seconds; all telemetry frames produced."""
    frames: list[bytes] = []
    for _ in range(round(seconds / s.config.physics_dt_s)):
        frames.extend(s.step().frames)
    return frames


def acks(client: Client, frames: list[bytes], command: int | None = None) -> list[Any]:
    return [
        m
        for m in client.parse(frames)
        if m.get_type() == "COMMAND_ACK" and (command is None or m.command == command)
    ]


def takeoff(s: Simulation, client: Client, seconds: float = 5.0) -> None:
    """Arm and take off to the default altitude, then settle (PX4 flavour)."""
    assert acks(client, s.receive(client.command(400, 1)))[0].result == 0
    assert acks(client, s.receive(client.command(22, NAN, NAN, NAN, NAN, NAN, NAN, NAN)))[0].result == 0
    run(s, seconds)


class UdpClient:
    """A ground station on a real loopback UDP socket (the vehicle runs udpout to its port)."""

    def __init__(self, port: int, signing_key: bytes | None = None, system_id: int = 255) -> None:
        import socket

        self.codec = Client(signing_key, system_id)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.vehicle: tuple[str, int] | None = None

    def recv(self, timeout_s: float = 2.0) -> list[Any]:
        """Messages waiting now, or the first datagram to arrive within timeout_s ([] if none)."""
        self.sock.settimeout(max(timeout_s, 1e-3))
        out: list[Any] = []
        try:
            while True:
                data, addr = self.sock.recvfrom(65535)
                self.vehicle = addr
                out.extend(self.codec.parse([data]))
                self.sock.settimeout(0.0)  # then drain what is already there
        except (BlockingIOError, TimeoutError):
            pass
        return out

    def wait_for(self, kind: str, timeout_s: float = 5.0, where: Any = None) -> Any:
        """The first message of a kind (and matching where(msg)) within timeout_s, else None."""
        import time

        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.recv(min(0.2, max(deadline - time.monotonic(), 0.01))):
                if m.get_type() == kind and (where is None or where(m)):
                    return m
        return None

    def send(self, frame: bytes) -> None:
        if self.vehicle is None:
            assert self.wait_for("HEARTBEAT") is not None, "no heartbeat from the vehicle"
        assert self.vehicle is not None
        self.sock.sendto(frame, self.vehicle)

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> Any:
        """Send a COMMAND_LONG; its COMMAND_ACK (None if none came)."""
        self.send(self.codec.command(command, *params))
        return self.wait_for("COMMAND_ACK", timeout_s, lambda m: m.command == command)

    def close(self) -> None:
        self.sock.close()
