"""A UDP relay between a vehicle and the daemon that can go silent: a radio link that drops out.

The vehicle sends to ``vehicle_side`` (127.0.0.1:port); the relay forwards each datagram to the
daemon and the daemon's replies back to the vehicle's last address. While ``blocked`` is set,
datagrams in both directions are read and dropped (counted), as on a link out of range.
"""

from __future__ import annotations

import select
import socket
import threading


class UdpRelay:
    """Vehicle <-> relay <-> daemon over loopback UDP (see the module docstring)."""

    def __init__(self, daemon_port: int) -> None:
        self.to_vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_vehicle.bind(("127.0.0.1", 0))
        self.to_daemon = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_daemon.bind(("127.0.0.1", 0))
        self.daemon_addr = ("127.0.0.1", daemon_port)
        self.vehicle_addr: tuple[str, int] | None = None
        self.blocked = threading.Event()
        self.dropped = 0
        self.forwarded = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-relay", daemon=True)

    @property
    def vehicle_port(self) -> int:
        return int(self.to_vehicle.getsockname()[1])

    def start(self) -> UdpRelay:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.to_vehicle.close()
        self.to_daemon.close()

    def _run(self) -> None:
        socks = [self.to_vehicle, self.to_daemon]
        while not self._stop.is_set():
            readable, _, _ = select.select(socks, [], [], 0.05)
            for sock in readable:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.to_vehicle:
                    self.vehicle_addr = addr
                self._forward(sock, data)

    def _forward(self, came_from: socket.socket, data: bytes) -> None:
        if self.blocked.is_set():
            self.dropped += 1
            return
        try:
            if came_from is self.to_vehicle:
                self.to_daemon.sendto(data, self.daemon_addr)
            elif self.vehicle_addr is not None:
                self.to_vehicle.sendto(data, self.vehicle_addr)
            self.forwarded += 1
        except OSError:  # the daemon is not listening (restarting): like a lost datagram
            self.dropped += 1
