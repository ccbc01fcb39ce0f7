"""UdpRouter (the tests' mavlink-router): who gets which datagram, over real loopback sockets."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest

from tests.companion.mission.udp_router import UdpRouter


def _listener() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    return sock


def _port(sock: socket.socket) -> int:
    return int(sock.getsockname()[1])


@pytest.fixture
def ends() -> Iterator[tuple[socket.socket, socket.socket, socket.socket, UdpRouter]]:
    vehicle, daemon, gcs = _listener(), _listener(), _listener()
    with UdpRouter((_port(daemon), _port(gcs))) as router:
        yield vehicle, daemon, gcs, router
    for sock in (vehicle, daemon, gcs):
        sock.close()


def _quiet(sock: socket.socket) -> bool:
    sock.settimeout(0.2)
    try:
        sock.recvfrom(65535)
    except TimeoutError:
        return True
    finally:
        sock.settimeout(2.0)
    return False


def test_vehicle_frames_reach_every_client_and_client_frames_the_vehicle_and_the_others(
    ends: tuple[socket.socket, socket.socket, socket.socket, UdpRouter],
) -> None:
    vehicle, daemon, gcs, router = ends
    vehicle.sendto(b"from vehicle", ("127.0.0.1", router.vehicle_port))
    got_d, via_d = daemon.recvfrom(65535)
    got_g, via_g = gcs.recvfrom(65535)
    assert got_d == got_g == b"from vehicle" and via_d != via_g  # one router socket per client
    daemon.sendto(b"from daemon", via_d)  # a udpin client answers the address it heard from
    assert vehicle.recvfrom(65535)[0] == b"from daemon"
    assert gcs.recvfrom(65535)[0] == b"from daemon"
    assert _quiet(daemon)  # never echoed to its sender
    gcs.sendto(b"from gcs", via_g)
    assert vehicle.recvfrom(65535)[0] == b"from gcs"
    assert daemon.recvfrom(65535)[0] == b"from gcs"
    assert _quiet(gcs)
    assert router.counts.from_vehicle == 1
    assert router.counts.from_client == {_port(daemon): 1, _port(gcs): 1}


def test_a_client_that_is_not_listening_loses_its_datagrams_and_the_others_still_get_theirs() -> None:
    vehicle, daemon = _listener(), _listener()
    gone = _listener()
    gone_port = _port(gone)
    gone.close()  # the ground station is not up yet: ICMP port unreachable on the router's socket
    try:
        with UdpRouter((_port(daemon), gone_port)) as router:
            for i in range(3):
                vehicle.sendto(b"beat %d" % i, ("127.0.0.1", router.vehicle_port))
                assert daemon.recvfrom(65535)[0] == b"beat %d" % i
            assert router.counts.from_vehicle == 3
    finally:
        vehicle.close()
        daemon.close()
