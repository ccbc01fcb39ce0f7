"""Zenoh: the session factory, and the SITL camera's detection messages over a real session."""

from __future__ import annotations

import contextlib
import queue
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.core import detections as det
from companion.net.zenoh_session import (
    EndpointError,
    ZenohEndpoints,
    check_endpoint,
    open_session,
    wait_for_peers,
)
from companion.worlds import generate_world, load_world, save_world
from sitl_stub.config import SitlConfig
from sitl_stub.server import SitlServer
from tests.sitl_stub.helpers import NAN, UdpClient


@pytest.mark.parametrize(
    ("endpoint", "message"),
    [
        ("127.0.0.1:7447", "expected <protocol>"),
        ("http/127.0.0.1:80", "protocol 'http'"),
        ("tcp/127.0.0.1", "<host>:<port>"),
        ("tcp/127.0.0.1:port", "not an integer"),
        ("tcp/:7447", "<host>:<port>"),
        ("tcp/127.0.0.1:70000", "outside"),
        ("tcp/127.0.0.1:0", "outside 1..65535"),
    ],
)
def test_malformed_endpoints_are_refused_by_name(endpoint: str, message: str) -> None:
    with pytest.raises(EndpointError, match=message) as err:
        check_endpoint(endpoint)
    assert endpoint in str(err.value)


def test_good_endpoints_and_the_config() -> None:
    for ep in ("tcp/127.0.0.1:7447", "udp/10.0.0.2:7447", "tcp/[::1]:7447", "tls/localhost:7447#iface=lo"):
        assert check_endpoint(ep) == ep
    assert check_endpoint("tcp/127.0.0.1:0", listen=True) == "tcp/127.0.0.1:0"
    with pytest.raises(EndpointError, match="at least one"):
        ZenohEndpoints()
    with pytest.raises(EndpointError, match="mode"):
        ZenohEndpoints(listen=("tcp/127.0.0.1:1",), mode="satellite")


@pytest.mark.integration
def test_two_peer_sessions_link_and_carry_a_message(tcp_port: int) -> None:
    got: queue.Queue[bytes] = queue.Queue()
    ep = f"tcp/127.0.0.1:{tcp_port}"
    with open_session(listen=[ep]) as a, open_session(connect=[ep]) as b:
        assert wait_for_peers(b, 1, timeout_s=5.0)
        sub = a.declare_subscriber("test/key", lambda s: got.put(bytes(s.payload.to_bytes())))
        pub = b.declare_publisher("test/key")
        deadline = time.monotonic() + 5.0
        while got.empty() and time.monotonic() < deadline:
            pub.put(b"hello")
            time.sleep(0.05)
        sub.undeclare()
        assert got.get_nowait() == b"hello"


@pytest.mark.integration
def test_a_dead_endpoint_opens_but_has_no_peer(tcp_port: int) -> None:
    with open_session(connect=[f"tcp/127.0.0.1:{tcp_port}"]) as s:
        assert not wait_for_peers(s, 1, timeout_s=0.3)


def _subscribe(session: Any, key: str) -> queue.Queue[bytes]:
    q: queue.Queue[bytes] = queue.Queue(maxsize=1000)

    def on_sample(sample: Any) -> None:
        with contextlib.suppress(queue.Full):  # a slow test drops, never blocks Zenoh's thread
            q.put_nowait(bytes(sample.payload.to_bytes()))

    session.declare_subscriber(key, on_sample)
    return q


@pytest.mark.integration
def test_camera_messages_arrive_over_zenoh_and_parse(tmp_path: Path, gcs_port: int, tcp_port: int) -> None:
    world = load_world(save_world(generate_world(5), tmp_path / "w.world"))
    ep = f"tcp/127.0.0.1:{tcp_port}"
    cfg = SitlConfig(
        mavlink=f"udpout:127.0.0.1:{gcs_port}", speedup=10.0, zenoh_listen=(ep,), vehicle_id="uav3"
    )
    server = SitlServer(cfg, world=world).start()
    gcs = UdpClient(gcs_port)
    try:
        with open_session(connect=[ep]) as sub_session:
            assert wait_for_peers(sub_session, 1, timeout_s=5.0)
            frames = _subscribe(sub_session, "uav/*/detections")
            assert gcs.command(400, 1).result == 0
            assert gcs.command(22, NAN, NAN, NAN, NAN, NAN, NAN, 488.0 + 10.0).result == 0
            got = []
            deadline = time.monotonic() + 10.0
            while len(got) < 12 and time.monotonic() < deadline:
                with contextlib.suppress(queue.Empty):
                    got.append(det.decode(frames.get(timeout=0.2)))
    finally:
        gcs.close()
        server.stop()
    assert server.error is None and server.publisher is None  # closed
    assert len(got) >= 12
    assert {m.vehicle_id for m in got} == {"uav3"} and {m.camera_id for m in got} == {"down0"}
    seqs = [m.seq for m in got]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    times = np.array([m.capture_time_s for m in got])
    assert np.all(np.diff(times) > 0) and np.allclose(np.diff(times) / np.diff(seqs), 0.5, atol=0.01)
    for m in got:
        assert m.grid == world.grid and m.altitude_m >= 2.0 and m.n_cells > 0
        assert np.all((m.error_rate > 0) & (m.error_rate < 0.5))
