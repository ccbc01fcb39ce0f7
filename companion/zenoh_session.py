"""Open a peer-mode Zenoh session from explicit endpoints (an I/O edge).

Used by the SITL camera and by the companion daemon. Multicast and gossip scouting are off:
peers meet only through the listen / connect endpoints given, so a test or a flight never
links to an unexpected session on the network. Endpoints look like ``tcp/127.0.0.1:7447``,
``udp/10.0.0.2:7447``, ``tls/host:7447``, ``quic/host:7447`` or ``tcp/[::1]:7447``.

Pitfalls this module guards against (see the project's Zenoh notes):

* a peer ``open()`` towards a dead endpoint "succeeds" with no link, so endpoints are
  validated here (a port that is not a number is otherwise silently accepted) and
  :func:`wait_for_peers` tells whether anybody is actually connected;
* a process that exits with a session still open can hang at exit: use the session as a
  context manager (``with open_session(...) as s:``) or close it in ``finally``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

LOCATOR_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")
MODES = ("peer", "client", "router")


class EndpointError(ValueError):
    """An endpoint string that is not a valid Zenoh locator; the message names it."""


def check_endpoint(endpoint: str, *, listen: bool = False) -> str:
    """Return endpoint unchanged if it is ``<proto>/<host>:<port>`` (port 0 only for listen)."""
    if not isinstance(endpoint, str) or "/" not in endpoint:
        raise EndpointError(
            f"Zenoh endpoint {endpoint!r}: expected <protocol>/<host>:<port>, e.g. tcp/127.0.0.1:7447"
        )
    proto, address = endpoint.split("/", 1)
    address = address.split("?", 1)[0].split("#", 1)[0]
    if proto not in LOCATOR_PROTOCOLS:
        raise EndpointError(
            f"Zenoh endpoint {endpoint!r}: protocol {proto!r} is not one of {LOCATOR_PROTOCOLS}"
        )
    if proto == "unixsock-stream":
        if not address:
            raise EndpointError(f"Zenoh endpoint {endpoint!r}: empty socket path")
        return endpoint
    host, sep, port_s = address.rpartition(":")
    if not sep or not host or host in ("[]",):
        raise EndpointError(f"Zenoh endpoint {endpoint!r}: expected <host>:<port> after {proto}/")
    try:
        port = int(port_s)
    except ValueError:
        raise EndpointError(f"Zenoh endpoint {endpoint!r}: port {port_s!r} is not an integer") from None
    lowest = 0 if listen else 1
    if not lowest <= port <= 65535:
        raise EndpointError(f"Zenoh endpoint {endpoint!r}: port {port} is outside {lowest}..65535")
    return endpoint


@dataclass(frozen=True)
class ZenohEndpoints:
    """Where a session listens and which peers it connects to.

    Attributes:
        listen: endpoints to accept peers on (port 0 picks a free port).
        connect: endpoints of peers to connect to (retried by Zenoh until they come up).
        mode: "peer" (default), "client" (needs a router among connect) or "router".
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    mode: str = "peer"

    def __post_init__(self) -> None:
        object.__setattr__(self, "listen", tuple(check_endpoint(e, listen=True) for e in self.listen))
        object.__setattr__(self, "connect", tuple(check_endpoint(e) for e in self.connect))
        if self.mode not in MODES:
            raise EndpointError(f"Zenoh mode {self.mode!r} is not one of {MODES}")
        if not self.listen and not self.connect:
            raise EndpointError(
                "a Zenoh session needs at least one listen or connect endpoint (scouting is off)"
            )


def session_config(endpoints: ZenohEndpoints) -> Any:
    """The zenoh.Config for endpoints: mode, listen/connect, multicast and gossip scouting off."""
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(endpoints.mode))
    cfg.insert_json5("listen/endpoints", json.dumps(list(endpoints.listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(endpoints.connect)))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    return cfg


def open_session(listen: Sequence[str] = (), connect: Sequence[str] = (), mode: str = "peer") -> Any:
    """Open a zenoh.Session (close it: ``with open_session(...) as s:``).

    Raises EndpointError naming a malformed endpoint, before anything is opened.
    """
    import zenoh

    endpoints = ZenohEndpoints(tuple(listen), tuple(connect), mode)
    return zenoh.open(session_config(endpoints))


def peer_count(session: Any) -> int:
    """Number of peers and routers this session is linked to now."""
    return len(list(session.info.peers_zid())) + len(list(session.info.routers_zid()))


def wait_for_peers(session: Any, n: int = 1, timeout_s: float = 5.0, poll_s: float = 0.02) -> bool:
    """Wait (wall clock) until the session has at least n peers; True if it happened in time."""
    deadline = time.monotonic() + timeout_s
    while True:
        if peer_count(session) >= n:
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
