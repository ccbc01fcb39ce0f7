"""The udpin peer lock over real loopback UDP (issue 21, finding 3): after discovery the link talks to
one vehicle (system, component, source address); a spoofer elsewhere changes nothing and hears nothing.
"""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Callable

import pytest

from companion.mavlink import Autopilot, MavlinkLink
from companion.mavlink.codec import MavlinkCodec, mavlink2
from companion.mavlink.values import LinkCounters
from tests.conftest import free_port

pytestmark = pytest.mark.integration
PX4_OFFBOARD = 6 << 16


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _drain(s: socket.socket) -> int:
    n = 0
    while True:
        try:
            s.recvfrom(65535)
        except BlockingIOError:
            return n
        n += 1


async def _until(check: Callable[[], bool], timeout_s: float) -> None:
    async def poll() -> None:
        while not check():
            await asyncio.sleep(0.01)

    await asyncio.wait_for(poll(), timeout_s)


def hostile_frames(codec: MavlinkCodec, t_ms: int) -> list[bytes]:
    """What a spoofer claiming system 1 component 1 sends: another autopilot, a pilot's mode, a clock
    going back, a landing, a position far away."""
    return [
        codec.encode(mavlink2.MAVLink_heartbeat_message(2, 3, 0, 3197958169 & 0xFFFFFFFF, 4, 3)),
        codec.encode(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 3 << 16, 4, 3)),  # PX4 POSCTL, disarmed
        codec.encode(mavlink2.MAVLink_system_time_message(0, max(t_ms - 50_000, 0))),
        codec.encode(mavlink2.MAVLink_attitude_message(max(t_ms - 60_000, 1), 0, 0, 3.0, 0, 0, 0)),
        codec.encode(mavlink2.MAVLink_extended_sys_state_message(0, 1)),
        codec.encode(mavlink2.MAVLink_local_position_ned_message(t_ms, 5e3, 5e3, -1.0, 0, 0, 0)),
    ]


async def _scenario() -> None:
    port = free_port()
    link = await MavlinkLink.open(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=5.0)
    vehicle_sock, attacker_sock = _sock(), _sock()
    vehicle = MavlinkCodec(1, 1, LinkCounters())
    spoofer = MavlinkCodec(1, 1, LinkCounters())
    try:
        t_ms = 100_000
        hb = mavlink2.MAVLink_heartbeat_message(2, 12, 129, PX4_OFFBOARD, 4, 3)  # PX4, armed, OFFBOARD
        vehicle_sock.sendto(vehicle.encode(hb), ("127.0.0.1", port))
        await link.wait_vehicle(3.0)
        assert link.locked_address == vehicle_sock.getsockname()
        for k in range(20):
            t_ms += 50
            vehicle_sock.sendto(vehicle.encode(mavlink2.MAVLink_attitude_message(t_ms, 0, 0, 0.5, 0, 0, 0)),
                                ("127.0.0.1", port))
            vehicle_sock.sendto(vehicle.encode(hb), ("127.0.0.1", port))
            for frame in hostile_frames(spoofer, t_ms):
                attacker_sock.sendto(frame, ("127.0.0.1", port))
            attacker_sock.sendto(bytes([k]) * 40, ("127.0.0.1", port))  # and garbage
            await asyncio.sleep(0.01)
        await _until(lambda: link.counters.foreign_address >= 20 * 7, 3.0)
        await _until(lambda: link.state.yaw_rad == 0.5, 3.0)
        st = link.state
        assert link.autopilot is Autopilot.PX4 and st.mode_name == "OFFBOARD" and st.armed
        assert st.position_ned_m == (0.0, 0.0, 0.0) and st.landed is None
        assert link.counters.vehicle_reboots == 0 and link.counters.foreign_address == 20 * 7
        link.send_setpoint((1, 2, -3), (0, 0, 0), (0, 0, 0), 0.0)
        await asyncio.sleep(0.2)
        assert _drain(attacker_sock) == 0  # not one of our datagrams went to the spoofer
        assert _drain(vehicle_sock) >= 1
    finally:
        await link.close()
        vehicle_sock.close()
        attacker_sock.close()


def test_a_spoofer_on_another_address_is_never_followed() -> None:
    asyncio.run(_scenario())


def test_non_finite_telemetry_from_the_vehicle_is_not_folded_in() -> None:
    from companion.mavlink.telemetry import TelemetryTracker

    tracker = TelemetryTracker()
    nan = float("nan")
    tracker.update(mavlink2.MAVLink_local_position_ned_message(1, 1.0, 2.0, 3.0, 0, 0, 0), 0.0, 0.0)
    tracker.update(mavlink2.MAVLink_local_position_ned_message(2, nan, 2.0, float("inf"), 0, 0, 0), 0.0, 0.0)
    tracker.update(mavlink2.MAVLink_attitude_message(3, 0, 0, nan, 0, 0, 0), 0.0, 0.0)
    assert tracker.state.position_ned_m == (1.0, 2.0, 3.0) and tracker.state.yaw_rad == 0.0
    assert tracker.non_finite == 2


async def _replay_while_down(tmp_key: str) -> None:
    from pathlib import Path

    key = bytes.fromhex(Path(tmp_key).read_text())
    port = free_port()
    link = await MavlinkLink.open(f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=0.5,
                                  signing_key_path=Path(tmp_key))
    vehicle = MavlinkCodec(1, 1, LinkCounters(), key)
    first, attacker, restarted = _sock(), _sock(), _sock()
    try:
        hb = mavlink2.MAVLink_heartbeat_message(2, 12, 129, PX4_OFFBOARD, 4, 3)
        recorded = [vehicle.encode(hb) for _ in range(30)]
        first.sendto(recorded[0], ("127.0.0.1", port))
        await link.wait_vehicle(3.0)
        for frame in recorded[1:]:  # all of them reached the daemon (and the attacker's recorder)
            first.sendto(frame, ("127.0.0.1", port))
            await asyncio.sleep(0.005)
        await _until(lambda: not link.connected, 3.0)  # the vehicle went quiet: the lock may move now
        for frame in recorded:  # ... but replayed signed heartbeats from elsewhere do not move it
            attacker.sendto(frame, ("127.0.0.1", port))
        await _until(lambda: link.counters.replayed == 30, 3.0)
        assert link.locked_address == first.getsockname() and not link.connected
        assert link.counters.received == 30
        restarted.sendto(vehicle.encode(hb), ("127.0.0.1", port))  # the vehicle itself, from a new port
        await _until(lambda: link.connected, 3.0)
        assert link.locked_address == restarted.getsockname()
        link.send_setpoint((0, 0, -5), (0, 0, 0), (0, 0, 0), 0.0)
        await asyncio.sleep(0.2)
        assert _drain(attacker) == 0 and _drain(restarted) >= 1
    finally:
        await link.close()
        for s in (first, attacker, restarted):
            s.close()


def test_replayed_signed_heartbeats_cannot_move_the_lock_while_the_link_is_down(tmp_path: object) -> None:
    import os
    from pathlib import Path

    key_file = Path(str(tmp_path)) / "k.key"
    key_file.write_text(os.urandom(32).hex())
    asyncio.run(_replay_while_down(str(key_file)))
