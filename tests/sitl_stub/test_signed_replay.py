"""Signed replays over real loopback UDP (issue 21, finding 4): MAVLink 2 signing's per-stream rules.

An attacker records signed datagrams (the ground station's commands, the vehicle's own telemetry)
and sends them again from its own socket. The stub accepts none of them and still takes fresh
signed frames; the companion's codec applies the same rules (one implementation:
``companion.mavlink.signing.SigningStreams``).
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.codec import MavlinkCodec as CompanionCodec
from companion.mavlink.signing import NEW_STREAM_WINDOW, SigningStreams, signature_of, signing_timestamp_now
from companion.mavlink.values import LinkCounters
from sitl_stub.config import SitlConfig
from sitl_stub.server import SitlServer
from tests.sitl_stub.helpers import UdpClient

KEY = bytes(range(7, 39))


def _signed_client(port: int) -> UdpClient:
    gcs = UdpClient(port, signing_key=KEY)
    gcs.codec.mav.signing.timestamp = signing_timestamp_now()
    return gcs


def _frame_count(datagram: bytes) -> int:
    """MAVLink 2 frames in a datagram (the vehicle sends a step's telemetry in one)."""
    i = n = 0
    while i < len(datagram):
        i += 12 + datagram[i + 1] + (13 if datagram[i + 2] & mavlink2.MAVLINK_IFLAG_SIGNED else 0)
        n += 1
    return n


def _collect(sock: socket.socket, seconds: float) -> list[bytes]:
    out: list[bytes] = []
    deadline = time.monotonic() + seconds
    sock.settimeout(0.05)
    while time.monotonic() < deadline:
        try:
            out.append(sock.recvfrom(65535)[0])
        except TimeoutError:
            continue
    return out


@pytest.mark.integration
def test_replayed_signed_frames_reach_nothing_and_fresh_ones_still_do(gcs_port: int) -> None:
    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{gcs_port}", speedup=2.0),
                        signing_key=KEY).start()
    gcs = _signed_client(gcs_port)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    try:
        assert gcs.wait_for("HEARTBEAT") is not None and gcs.vehicle is not None
        recorded = [gcs.codec.pack(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)) for _ in range(20)]
        for frame in recorded:
            gcs.sock.sendto(frame, gcs.vehicle)
        arm = gcs.codec.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        disarm = gcs.codec.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        for frame in (arm, disarm):
            gcs.sock.sendto(frame, gcs.vehicle)
            time.sleep(0.1)
        vehicle_datagrams = _collect(gcs.sock, 1.0)  # the vehicle's own signed telemetry
        assert len(vehicle_datagrams) > 20
        assert all(f[2] & mavlink2.MAVLINK_IFLAG_SIGNED for f in vehicle_datagrams)
        time.sleep(0.2)
        before = server.status().link
        assert not server.status().armed
        replays = [arm] * 50 + recorded * 5 + vehicle_datagrams  # commands, heartbeats and reflections
        for i, frame in enumerate(replays):
            attacker.sendto(frame, gcs.vehicle)
            if i % 20 == 19:
                time.sleep(0.005)  # paced: the socket buffer must not drop any
        deadline = time.monotonic() + 5.0
        while server.status().link["datagrams_in"] - before["datagrams_in"] < len(replays):
            assert time.monotonic() < deadline, "the stub did not read every replayed datagram"
            time.sleep(0.05)
        after = server.status().link
        assert after["received"] == before["received"]  # 0 replays accepted
        assert not server.status().armed  # the replayed ARM did nothing
        assert after["replayed"] - before["replayed"] == 50 + len(recorded) * 5
        reflected = after["reflected"] - before["reflected"]
        assert reflected == sum(map(_frame_count, vehicle_datagrams))  # every frame of them
        ack = gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # a fresh frame still works
        assert ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED
        assert server.status().armed
    finally:
        attacker.close()
        gcs.close()
        server.stop()
    assert server.error is None


def _frames(codec: CompanionCodec, n: int) -> list[bytes]:
    return [codec.encode(mavlink2.MAVLink_heartbeat_message(2, 12, 128, 6 << 16, 4, 3)) for _ in range(n)]


def test_the_companion_codec_applies_the_same_rules() -> None:
    vehicle = CompanionCodec(1, 1, LinkCounters(), KEY)
    daemon = CompanionCodec(245, 191, LinkCounters(), KEY)
    fresh = _frames(vehicle, 30)
    assert sum(len(daemon.decode(f)) for f in fresh) == 30
    assert sum(len(daemon.decode(f)) for f in fresh) == 0  # the same datagrams again
    assert daemon.counters.replayed == 30
    own = _frames(daemon, 5)  # our own frames sent back to us
    assert sum(len(daemon.decode(f)) for f in own) == 0 and daemon.counters.reflected == 5
    assert len(daemon.decode(_frames(vehicle, 1)[0])) == 1  # the vehicle's next frame is fine


def _signed_at(key: bytes, system_id: int, timestamp: int, link_id: int = 0) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp - 1  # pymavlink signs with timestamp + 1
    return bytes(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav))


def test_signing_streams_rules_in_order() -> None:
    now = 10 * NEW_STREAM_WINDOW
    s = SigningStreams({(245, 191)})
    assert s.check(KEY, _signed_at(KEY, 1, now), 1, 1, now) is None
    assert s.check(KEY, _signed_at(KEY, 1, now), 1, 1, now) == "replayed"  # not increasing
    assert s.check(KEY, _signed_at(KEY, 1, now + 1), 1, 1, now) is None
    assert s.check(KEY, _signed_at(KEY, 1, now, link_id=3), 1, 1, now) is None  # another link: a stream
    old = now - NEW_STREAM_WINDOW - 10
    assert s.check(KEY, _signed_at(KEY, 2, old), 2, 1, now) == "stale_stream"
    # the newest timestamp seen counts even when our own clock is behind (a reflection from a new source)
    assert s.check(KEY, _signed_at(KEY, 3, old), 3, 1, 0) == "stale_stream"
    assert s.check(KEY, _signed_at(bytes(32), 4, now + 5), 4, 1, now) == "bad_signature"
    assert s.check(KEY, _signed_at(KEY, 245, now + 5), 245, 191, now) == "reflected"
    assert dict(s.rejected) == {"replayed": 1, "stale_stream": 2, "bad_signature": 1, "reflected": 1}


def test_a_forged_frame_cannot_move_a_stream_timestamp() -> None:
    now = 10 * NEW_STREAM_WINDOW
    s = SigningStreams()
    forged = bytearray(_signed_at(KEY, 1, 2**48 - 1))
    forged[-6:] = bytes(6)
    assert s.check(KEY, forged, 1, 1, now) == "bad_signature"
    assert s.check(KEY, _signed_at(KEY, 1, now), 1, 1, now) is None  # pymavlink 2.4 would refuse this
    frame = _signed_at(KEY, 1, now + 1)
    assert frame[-6:] == signature_of(KEY, frame[:-6])
