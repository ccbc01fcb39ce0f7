"""The SITL camera over mutual TLS: its ACL sends detections only to the daemon and ground CNs."""

from __future__ import annotations

import contextlib
import queue
import socket
import time
from pathlib import Path
from typing import Any

import pytest

from companion.core import detections as det
from companion.net.keys import init_keys, issue
from companion.net.zenoh_session import TlsFiles, ZenohSecurity, daemon_grants, open_session
from companion.worlds import generate_world, load_world, save_world
from sitl_stub import __main__ as cli
from sitl_stub.config import SitlConfig
from sitl_stub.server import SitlServer
from tests.conftest import free_port
from tests.sitl_stub.helpers import NAN, UdpClient

KEY = "uav/uav1/detections"


def _tls(folder: Path, name: str) -> TlsFiles:
    return TlsFiles(folder / "ca.pem", folder / f"{name}.pem", folder / f"{name}-key.pem")


def _listener(folder: Path, name: str, ep: str) -> tuple[Any, queue.Queue[bytes]]:
    """A session with name's certificate that lets the camera CN put detections to it."""
    grants = daemon_grants(KEY, "uav/uav1/mission/status", ("uav1-camera",), ())
    session = open_session([ep], [], security=ZenohSecurity(_tls(folder, name), grants))
    q: queue.Queue[bytes] = queue.Queue(maxsize=1000)

    def on_sample(sample: Any) -> None:
        with contextlib.suppress(queue.Full):
            q.put_nowait(bytes(sample.payload.to_bytes()))

    session.declare_subscriber(KEY, on_sample)
    return session, q


@pytest.mark.integration
def test_the_tls_camera_publishes_only_to_allowed_identities(tmp_path: Path, gcs_port: int) -> None:
    keys = tmp_path / "keys"
    init_keys(keys, "uav1")
    issue(keys, "uav1-intruder")  # a valid certificate of this CA the camera does not send to
    world = load_world(save_world(generate_world(5), tmp_path / "w.world"))
    daemon_ep = f"tls/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    intruder_ep = f"tls/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
    daemon, from_daemon = _listener(keys, "daemon", daemon_ep)
    intruder, from_intruder = _listener(keys, "uav1-intruder", intruder_ep)
    cfg = SitlConfig(
        mavlink=f"udpout:127.0.0.1:{gcs_port}", speedup=10.0, zenoh_connect=(daemon_ep, intruder_ep),
        zenoh_tls=_tls(keys, "camera"),
    )
    server = SitlServer(cfg, world=world).start()
    gcs = UdpClient(gcs_port)
    got: list[det.DetectionMessage] = []
    try:
        assert gcs.command(400, 1).result == 0
        assert gcs.command(22, NAN, NAN, NAN, NAN, NAN, NAN, 488.0 + 10.0).result == 0
        deadline = time.monotonic() + 10.0
        while len(got) < 4 and time.monotonic() < deadline:
            with contextlib.suppress(queue.Empty):
                got.append(det.decode(from_daemon.get(timeout=0.2)))
        assert len(list(intruder.info.peers_zid())) == 1  # linked (valid certificate) ...
    finally:
        gcs.close()
        server.stop()
        daemon.close()
        intruder.close()
    assert server.error is None and len(got) >= 4 and {m.camera_id for m in got} == {"down0"}
    assert from_intruder.empty()  # ... but the camera's ACL sends it nothing


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--zenoh-ca", "CA"], "missing --zenoh-cert, --zenoh-key"),
        (["--zenoh-ca", "CA", "--zenoh-cert", "CERT", "--zenoh-key", "/no/such-key.pem"], "--zenoh-key: "),
        (["--zenoh-ca", "CERT", "--zenoh-cert", "CA", "--zenoh-key", "CERT"], "not a PEM private key"),
        (["--zenoh-ca", "CA", "--zenoh-cert", "CERT", "--zenoh-key", "KEY", "--tcp"], "must be tls/"),
        (["--zenoh-allow-subscriber", "x", "--tcp"], "needs TLS"),
    ],
)
def test_tls_flags_are_checked_naming_the_flag(
    tmp_path: Path, extra: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    init_keys(tmp_path, "uav1")
    files = {"CA": "ca.pem", "CERT": "camera.pem", "KEY": "camera-key.pem"}
    argv = [str(tmp_path / files[a]) if a in files else a for a in extra if a != "--tcp"]
    ep = ["--zenoh-connect", "tcp/127.0.0.1:9" if "--tcp" in extra else "tls/127.0.0.1:9"]
    world = save_world(generate_world(1), tmp_path / "w.world")
    assert cli.main(["--mavlink", "udpout:127.0.0.1:9", "--world", str(world), *ep, *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
