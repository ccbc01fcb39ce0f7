"""Helpers of the Zenoh security tests: key sets, role sessions and hostile peers on loopback."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from companion.net.keys import peer_files
from companion.net.zenoh_session import (
    AclGrant,
    TlsFiles,
    ZenohEndpoints,
    ZenohSecurity,
    camera_grants,
    daemon_grants,
    ground_grants,
    open_session,
    session_config,
)

VEHICLE = "uav1"
DET_KEY = f"uav/{VEHICLE}/detections"
STATUS_KEY = f"uav/{VEHICLE}/mission/status"
CAMERA_CN, DAEMON_CN, GROUND_CN = f"{VEHICLE}-camera", f"{VEHICLE}-daemon", f"{VEHICLE}-ground"


def tls_endpoint(port: int) -> str:
    return f"tls/127.0.0.1:{port}"


def tls_files(folder: Path, role: str) -> TlsFiles:
    f = peer_files(folder, role)
    return TlsFiles(f.ca_certificate, f.certificate, f.private_key)


def camera_security(folder: Path, role: str = "camera") -> ZenohSecurity:
    """The camera role's security, with role's certificate (another role's cert: a misused key)."""
    return ZenohSecurity(tls_files(folder, role), camera_grants(DET_KEY, (DAEMON_CN, GROUND_CN)))


def ground_security(folder: Path, role: str = "ground") -> ZenohSecurity:
    grants = ground_grants(DET_KEY, STATUS_KEY, (DAEMON_CN,), (CAMERA_CN,))
    return ZenohSecurity(tls_files(folder, role), grants)


def daemon_security(folder: Path, role: str = "daemon") -> ZenohSecurity:
    grants = daemon_grants(DET_KEY, STATUS_KEY, (CAMERA_CN,), (GROUND_CN,))
    return ZenohSecurity(tls_files(folder, role), grants)


def hostile_security(folder: Path, role: str) -> ZenohSecurity:
    """A peer holding folder's role certificate that allows itself to put anything anywhere."""
    cns = (CAMERA_CN, DAEMON_CN, GROUND_CN)
    grants = (
        AclGrant(("put", "declare_subscriber"), "egress", ("**",), cns),
        AclGrant(("put", "declare_subscriber"), "ingress", ("**",), cns),
    )
    return ZenohSecurity(tls_files(folder, role), grants)


def open_no_cert_tls_peer(connect: str) -> Any:
    """A TLS peer that trusts folder-less defaults: no client certificate at all."""
    import zenoh

    cfg = session_config(ZenohEndpoints((), (connect,)))
    cfg.insert_json5("transport/link/tls", json.dumps({"enable_mtls": False}))
    return zenoh.open(cfg)


def open_plain_peer(connect: str) -> Any:
    """A plaintext TCP peer aimed at the same port (no TLS at all)."""
    return open_session(connect=[connect])


def linked_within(session: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if list(session.info.peers_zid()):
            return True
        time.sleep(0.02)
    return False
