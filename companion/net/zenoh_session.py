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

Security (:class:`ZenohSecurity`): mutual TLS plus an access-control list, default deny.
Every peer holds the CA certificate, its own certificate and key (``companion keys``); a peer
without a certificate from that CA never links (``tls/`` endpoints only). The ACL then names
linked peers by their certificate's common name: a grant allows some message kinds (``put``,
``declare_subscriber``) on some key expressions, in one direction (``ingress`` = the named
peer sends to us, ``egress`` = we send to it). Everything not granted is dropped silently by
Zenoh, before any callback runs. :func:`daemon_grants`, :func:`camera_grants` and
:func:`ground_grants` are the three roles' lists.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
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


class SecurityFileError(ValueError):
    """A TLS file that is missing, unreadable or not what it should be; the message names it."""


TLS_FILE_KINDS = {"ca_certificate": "certificate", "certificate": "certificate", "private_key": "private key"}


def check_tls_file(name: str, path: Path) -> Path:
    """Return path if it is a readable PEM file of the kind name says (SecurityFileError naming both)."""
    kind = TLS_FILE_KINDS[name]
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise SecurityFileError(f"{name} {path}: no such file") from None
    except OSError as exc:
        raise SecurityFileError(f"{name} {path}: cannot be read ({exc.strerror or exc})") from None
    marker = b"PRIVATE KEY-----" if kind == "private key" else b"-----BEGIN CERTIFICATE-----"
    if marker not in data:
        raise SecurityFileError(f"{name} {path}: not a PEM {kind}")
    return Path(path)


@dataclass(frozen=True)
class TlsFiles:
    """One peer's mutual-TLS files (PEM), each checked readable and of the right kind.

    Attributes:
        ca_certificate: the CA that signs every peer of the network.
        certificate / private_key: this peer's own certificate (its CN is its ACL identity) and key.
    """

    ca_certificate: Path
    certificate: Path
    private_key: Path

    def __post_init__(self) -> None:
        for name in TLS_FILE_KINDS:
            object.__setattr__(self, name, check_tls_file(name, getattr(self, name)))

    def json(self) -> dict[str, Any]:
        """The ``transport/link/tls`` section: same certificate to listen and to connect, mTLS on."""
        files = (self.ca_certificate, self.certificate, self.private_key)
        ca, cert, key = (str(Path(p).resolve()) for p in files)
        return {
            "root_ca_certificate": ca,
            "listen_certificate": cert,
            "listen_private_key": key,
            "connect_certificate": cert,
            "connect_private_key": key,
            "enable_mtls": True,
            "verify_name_on_connect": True,
        }


ACL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
ACL_FLOWS = ("ingress", "egress")


@dataclass(frozen=True)
class AclGrant:
    """Allow messages on key_exprs in flow with the peers whose certificate CN is in common_names.

    ``ingress``: those peers send them to us; ``egress``: we send them to those peers.
    """

    messages: tuple[str, ...]
    flow: str
    key_exprs: tuple[str, ...]
    common_names: tuple[str, ...]

    def __post_init__(self) -> None:
        for m in self.messages:
            if m not in ACL_MESSAGES:
                raise ValueError(f"ACL message {m!r} is not one of {ACL_MESSAGES}")
        if self.flow not in ACL_FLOWS:
            raise ValueError(f"ACL flow {self.flow!r} is not one of {ACL_FLOWS}")
        if not self.messages or not self.key_exprs:
            raise ValueError("an ACL grant needs at least one message kind and one key expression")
        for cn in self.common_names:
            if not (isinstance(cn, str) and cn and cn.strip() == cn):
                raise ValueError(f"ACL common name {cn!r} must be a non-empty string without outer spaces")


@dataclass(frozen=True)
class ZenohSecurity:
    """Mutual TLS with these files and an ACL of these grants (default deny: nothing else passes)."""

    tls: TlsFiles
    grants: tuple[AclGrant, ...]

    def acl_json(self) -> dict[str, Any]:
        """The ``access_control`` section (one rule, subject and policy per grant)."""
        rules, subjects, policies = [], [], []
        for k, g in enumerate(g for g in self.grants if g.common_names):
            rules.append({"id": f"r{k}", "permission": "allow", "flows": [g.flow],
                          "messages": list(g.messages), "key_exprs": list(g.key_exprs)})
            subjects.append({"id": f"s{k}", "cert_common_names": list(g.common_names)})
            policies.append({"rules": [f"r{k}"], "subjects": [f"s{k}"]})
        return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
                "policies": policies}


def daemon_grants(
    detections_key: str, status_key: str, camera_cns: Sequence[str], ground_cns: Sequence[str]
) -> tuple[AclGrant, ...]:
    """The daemon: detections only from the cameras, status only to the ground stations."""
    cams, grounds = tuple(camera_cns), tuple(ground_cns)
    return (
        AclGrant(("put",), "ingress", (detections_key,), cams),
        AclGrant(("declare_subscriber",), "egress", (detections_key,), cams),
        AclGrant(("put",), "egress", (status_key,), grounds),
        AclGrant(("declare_subscriber",), "ingress", (status_key,), grounds),
    )


def camera_grants(detections_key: str, subscriber_cns: Sequence[str]) -> tuple[AclGrant, ...]:
    """The camera: puts its detections to the named subscribers (daemon, ground); takes nothing in."""
    subs = tuple(subscriber_cns)
    return (
        AclGrant(("put",), "egress", (detections_key,), subs),
        AclGrant(("declare_subscriber",), "ingress", (detections_key,), subs),
    )


def ground_grants(
    detections_key: str, status_key: str, daemon_cns: Sequence[str], camera_cns: Sequence[str]
) -> tuple[AclGrant, ...]:
    """A ground station: status only from the daemon, detections (to watch) only from the cameras."""
    daemons, cams = tuple(daemon_cns), tuple(camera_cns)
    return (
        AclGrant(("put",), "ingress", (status_key,), daemons),
        AclGrant(("declare_subscriber",), "egress", (status_key,), daemons),
        AclGrant(("put",), "ingress", (detections_key,), cams),
        AclGrant(("declare_subscriber",), "egress", (detections_key,), cams),
    )


def check_secure_endpoints(endpoints: ZenohEndpoints) -> None:
    """With TLS on, every endpoint must be tls/ (a tcp/ one would carry anyone's traffic)."""
    for ep in (*endpoints.listen, *endpoints.connect):
        if not ep.startswith("tls/"):
            raise EndpointError(
                f"Zenoh endpoint {ep!r}: with TLS configured every endpoint must be tls/<host>:<port>"
            )


def session_config(endpoints: ZenohEndpoints, security: ZenohSecurity | None = None) -> Any:
    """The zenoh.Config for endpoints: mode, listen/connect, multicast and gossip scouting off;
    with security, mutual TLS and the ACL (endpoints must then all be tls/)."""
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(endpoints.mode))
    cfg.insert_json5("listen/endpoints", json.dumps(list(endpoints.listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(endpoints.connect)))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    if security is not None:
        check_secure_endpoints(endpoints)
        cfg.insert_json5("transport/link/tls", json.dumps(security.tls.json()))
        cfg.insert_json5("access_control", json.dumps(security.acl_json()))
    return cfg


def open_session(
    listen: Sequence[str] = (), connect: Sequence[str] = (), mode: str = "peer",
    security: ZenohSecurity | None = None,
) -> Any:
    """Open a zenoh.Session (close it: ``with open_session(...) as s:``); security: mTLS + ACL.

    Raises EndpointError naming a malformed endpoint, before anything is opened.
    """
    import zenoh

    endpoints = ZenohEndpoints(tuple(listen), tuple(connect), mode)
    return zenoh.open(session_config(endpoints, security))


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
