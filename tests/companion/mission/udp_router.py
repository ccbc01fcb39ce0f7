"""A MAVLink router for tests: one vehicle link fanned out to several clients, as mavlink-router does.

The vehicle (the SITL stub, ``udpout``) sends to ``vehicle_port``; every datagram from it goes to
every client (the daemon's ``udpin`` port, a ground station's ``udpin`` port), and every datagram
from a client goes to the vehicle and to the other clients (so the daemon also hears the ground
station's heartbeats, from the router's one address, as on a vehicle with mavlink-router). Each
client gets its own socket, so a client's replies are told apart by the socket they reach.
Datagrams are forwarded whole (MAVLink over UDP is one or more whole frames per datagram); a
client that is not listening yet loses what was sent to it, like a lost datagram.
"""

from __future__ import annotations

import select
import socket
import threading
from dataclasses import dataclass, field


@dataclass
class RouteCounts:
    """Datagrams forwarded per direction: from the vehicle, and from each client (by its port)."""

    from_vehicle: int = 0
    from_client: dict[int, int] = field(default_factory=dict)
    send_errors: int = 0


class UdpRouter:
    """Vehicle <-> router <-> clients over loopback UDP (see the module docstring); a context manager."""

    def __init__(self, client_ports: tuple[int, ...]) -> None:
        self.vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_sock.bind(("127.0.0.1", 0))
        self.vehicle_addr: tuple[str, int] | None = None
        self.clients: dict[int, socket.socket] = {}
        for port in client_ports:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", 0))
            self.clients[port] = sock
        self.counts = RouteCounts(from_client={port: 0 for port in client_ports})
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="udp-router", daemon=True)

    @property
    def vehicle_port(self) -> int:
        return int(self.vehicle_sock.getsockname()[1])

    def start(self) -> UdpRouter:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.vehicle_sock.close()
        for sock in self.clients.values():
            sock.close()

    def __enter__(self) -> UdpRouter:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        port_of = {sock: port for port, sock in self.clients.items()}
        socks = [self.vehicle_sock, *self.clients.values()]
        while not self._stop.is_set():
            readable, _, _ = select.select(socks, [], [], 0.05)
            for sock in readable:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:  # ICMP port unreachable from a client not listening yet
                    continue
                if sock is self.vehicle_sock:
                    self.vehicle_addr = addr
                    self.counts.from_vehicle += 1
                    self._to_clients(data, skip=None)
                else:
                    port = port_of[sock]
                    self.counts.from_client[port] += 1
                    if self.vehicle_addr is not None:
                        self._send(self.vehicle_sock, data, self.vehicle_addr)
                    self._to_clients(data, skip=port)

    def _to_clients(self, data: bytes, skip: int | None) -> None:
        for port, sock in self.clients.items():
            if port != skip:
                self._send(sock, data, ("127.0.0.1", port))

    def _send(self, sock: socket.socket, data: bytes, addr: tuple[str, int]) -> None:
        try:
            sock.sendto(data, addr)
        except OSError:
            self.counts.send_errors += 1
