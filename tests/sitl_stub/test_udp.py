"""The SITL server over real loopback UDP: commands, garbage, signing, the offboard-loss failsafe."""

from __future__ import annotations

import math
import socket
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.transport import LinkOpenError
from sitl_stub.config import SitlConfig
from sitl_stub.modes import px4_custom_mode
from sitl_stub.server import DATAGRAM_BYTES, SitlServer, datagrams
from tests.conftest import free_port
from tests.sitl_stub.helpers import NAN, Client, UdpClient

pytestmark = pytest.mark.integration
KEY = bytes(range(100, 132))


def test_unknown_commands_are_answered_unsupported(vehicle: SitlServer, gcs: UdpClient) -> None:
    ack = gcs.command(31337, 1, 2, 3)
    assert ack is not None and ack.result == mavlink2.MAV_RESULT_UNSUPPORTED
    ack = gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert gcs.wait_for("HEARTBEAT", where=lambda m: m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)


def test_garbage_datagrams_are_survived_and_counted(vehicle: SitlServer, gcs: UdpClient) -> None:
    frame = gcs.codec.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    junk = [
        b"",
        b"\xfd",
        b"\xfe\x09",
        frame[:9],
        frame[:-1],
        bytes(range(256)) * 4,
        b"\xfd" * 1000,
        frame[:-2] + bytes([frame[-2] ^ 0x55, frame[-1]]),
    ]
    for datagram in junk * 5:
        gcs.send(datagram)
    time.sleep(0.2)
    assert not vehicle.status().armed
    ack = gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED
    link = vehicle.status().link
    assert link["datagrams_in"] >= 41 and link["truncated"] + link["bad_data"] >= 30
    assert vehicle.error is None


def test_signing_rejects_an_unsigned_arm_command(gcs_port: int) -> None:
    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{gcs_port}"), signing_key=KEY).start()
    unsigned = UdpClient(gcs_port)
    try:
        assert unsigned.wait_for("HEARTBEAT") is not None  # the vehicle's own messages are signed
        assert unsigned.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=1.0) is None
        status = server.status()
        assert not status.armed and status.link["unsigned_rejected"] == 1
        signed = unsigned.codec.mav.signing
        signed.secret_key, signed.sign_outgoing = KEY, True
        signed.timestamp = int((time.time() - 1_420_070_400) * 100_000)
        ack = unsigned.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == mavlink2.MAV_RESULT_ACCEPTED and server.status().armed
    finally:
        unsigned.close()
        server.stop()


def _setpoint(gcs: UdpClient, x: float) -> None:
    gcs.send(
        gcs.codec.pack(
            mavlink2.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, mavlink2.MAV_FRAME_LOCAL_NED, 0x0DF8, x, 0.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
    )


def test_offboard_loss_failsafe_fires(gcs: UdpClient, gcs_port: int) -> None:
    # speedup 2: the 1 s (simulated) timeout is 0.5 s of wall time, far above this test's 50 ms stream period
    vehicle = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{gcs_port}", speedup=2.0)).start()
    try:
        _fly_offboard_then_stop(vehicle, gcs)
    finally:
        vehicle.stop()
    assert vehicle.error is None


def _fly_offboard_then_stop(vehicle: SitlServer, gcs: UdpClient) -> None:
    assert gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert gcs.command(mavlink2.MAV_CMD_NAV_TAKEOFF, *([NAN] * 7)).result == 0
    loiter = px4_custom_mode(4, 3)
    assert gcs.wait_for("HEARTBEAT", 10.0, lambda m: m.custom_mode == loiter) is not None
    _setpoint(gcs, 2.0)
    assert gcs.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 6).result == 0
    for _ in range(20):  # 20 Hz wall = 10 Hz simulated at speedup 2: above PX4's 2 Hz
        _setpoint(gcs, 2.0)
        time.sleep(0.05)
    assert vehicle.status().mode == "OFFBOARD"
    text = gcs.wait_for("STATUSTEXT", 5.0, lambda m: "offboard" in m.text)
    assert text is not None and "hold" in text.text
    assert gcs.wait_for("HEARTBEAT", 5.0, lambda m: m.custom_mode == loiter) is not None
    status = vehicle.status()
    assert status.failsafe == "offboard_loss" and status.armed
    assert status.t_s - vehicle.sim.autopilot.last_setpoint_s >= 1.0
    assert math.hypot(*status.vehicle.vel_ned_m_s[:2]) < 3.0


def test_udpin_answers_whoever_speaks(gcs_port: int) -> None:
    vehicle_port = free_port()
    server = SitlServer(SitlConfig(mavlink=f"udpin:127.0.0.1:{vehicle_port}", speedup=2.0)).start()
    gcs = UdpClient(gcs_port)
    try:
        gcs.vehicle = ("127.0.0.1", vehicle_port)
        gcs.send(gcs.codec.pack(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))
        assert gcs.wait_for("HEARTBEAT") is not None
        assert (
            gcs.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result
            == 0
        )
    finally:
        gcs.close()
        server.stop()


def test_a_port_in_use_is_a_clear_error() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        with pytest.raises(LinkOpenError, match=f"udpin:127.0.0.1:{port}'.*Address already in use"):
            SitlServer(SitlConfig(mavlink=f"udpin:127.0.0.1:{port}"))


def test_udpbcast_broadcasts_until_answered_then_answers_the_sender() -> None:
    port = free_port()
    client = Client()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("0.0.0.0", port))  # a broadcast reaches only a socket bound to every address
        gcs.settimeout(2.0)
        server = SitlServer(SitlConfig(mavlink=f"udpbcast:127.255.255.255:{port}", speedup=2.0)).start()
        try:
            data, vehicle = gcs.recvfrom(65535)
            assert client.parse([data]) and server.link.peer == ("127.255.255.255", port)
            version = mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            request = client.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, version)
            gcs.sendto(request, vehicle)
            deadline = time.monotonic() + 3.0
            acks: list[Any] = []
            while not acks and time.monotonic() < deadline:
                acks = [m for m in client.parse([gcs.recvfrom(65535)[0]]) if m.get_type() == "COMMAND_ACK"]
            assert acks and acks[0].result == mavlink2.MAV_RESULT_ACCEPTED
            assert server.link.peer == ("127.0.0.1", port)  # unicast to whoever answered
        finally:
            server.stop()


def test_datagrams_carry_whole_frames_in_order_within_the_limit() -> None:
    client = Client()
    frames = [client.pack(mavlink2.MAVLink_statustext_message(6, b"x" * (i % 50), 0, 0)) for i in range(80)]
    out = datagrams(frames)
    assert b"".join(out) == b"".join(frames)  # nothing lost, reordered or split...
    assert all(len(d) <= DATAGRAM_BYTES for d in out) and len(out) < len(frames)
    # ...and cut at frame boundaries
    assert [m.text for m in client.parse(out)] == [m.text for m in client.parse(frames)]
    assert datagrams([frames[0]]) == [frames[0]] and datagrams([]) == []
    assert datagrams([frames[5], frames[6]], limit=1) == [frames[5], frames[6]]  # a longer frame goes alone


def test_one_step_of_telemetry_arrives_in_one_datagram(vehicle: SitlServer, gcs: UdpClient) -> None:
    """LOCAL_POSITION_NED, GLOBAL_POSITION_INT and ATTITUDE fall due in the same physics steps."""
    gcs.sock.settimeout(2.0)
    for _ in range(200):
        data = gcs.sock.recvfrom(65535)[0]
        kinds = [m.get_type() for m in gcs.codec.parse([data])]
        if "LOCAL_POSITION_NED" in kinds:
            assert {"GLOBAL_POSITION_INT", "ATTITUDE"} <= set(kinds), kinds
            return
    raise AssertionError("no LOCAL_POSITION_NED")


def test_pymavlinks_mavutil_reads_every_frame_of_a_batched_datagram(gcs_port: int) -> None:
    """mavutil (MAVProxy's reader) parses a datagram frame by frame: all three 30 Hz streams come."""
    import os

    from pymavlink import mavutil

    os.environ.setdefault("MAVLINK20", "1")
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", dialect="ardupilotmega")
    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{gcs_port}", speedup=5.0)).start()
    try:
        counts = dict.fromkeys(("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ATTITUDE"), 0)
        deadline = time.monotonic() + 5.0
        while min(counts.values()) < 30 and time.monotonic() < deadline:
            m = conn.recv_match(type=list(counts), blocking=True, timeout=0.5)
            if m is not None:
                counts[m.get_type()] += 1
        assert min(counts.values()) >= 30 and max(counts.values()) - min(counts.values()) <= 2, counts
    finally:
        server.stop()
        conn.close()
    assert server.error is None
