"""A ground station's mode change during offboard flight: reported in HEARTBEAT and flown.

Two MAVLink clients on real loopback UDP through a router (as mavlink-router on a vehicle):
a companion (system 245) flying the stub offboard with a setpoint stream towards a point
60 m north, and a ground station (system 255) that switches the vehicle to its hold mode
(PX4 AUTO.LOITER, ArduPilot LOITER) half way. The ground station must see the new
custom_mode in HEARTBEAT, and the vehicle must stop where it was although the companion's
setpoints keep arriving.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_stub.config import SitlConfig
from sitl_stub.modes import FLAVOURS
from sitl_stub.server import SitlServer
from tests.companion.mission.udp_router import UdpRouter
from tests.conftest import free_port
from tests.sitl_stub.helpers import NAN, UdpClient

pytestmark = pytest.mark.integration

SPEEDUP = 4.0
TARGET_NORTH_M = 60.0
# DO_SET_MODE params (base mode CUSTOM_MODE_ENABLED, main mode, sub mode) per flavour
OFFBOARD = {"px4": (1, 6, 0), "ardupilot": (1, 4, 0)}  # OFFBOARD / GUIDED
HOLD = {"px4": (1, 4, 3), "ardupilot": (1, 5, 0)}  # AUTO.LOITER / LOITER
HOLD_NAME = {"px4": "AUTO.LOITER", "ardupilot": "LOITER"}


class SetpointStream:
    """The companion's offboard stream: one position setpoint every 20 ms of wall time."""

    def __init__(self, client: UdpClient) -> None:
        self.client = client
        self.frame = client.codec.pack(
            mavlink2.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, 0x0DF8, TARGET_NORTH_M, 0.0, -5.0, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="setpoints", daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            self.client.send(self.frame)
            self.sent += 1

    def start(self) -> SetpointStream:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


@pytest.fixture
def rig(request: pytest.FixtureRequest) -> Iterator[tuple[SitlServer, UdpClient, UdpClient]]:
    """(vehicle, companion client, ground station client), the vehicle behind a router."""
    autopilot = request.param
    companion, gcs = UdpClient(free_port(), system_id=245), UdpClient(free_port())
    router = UdpRouter((companion.sock.getsockname()[1], gcs.sock.getsockname()[1])).start()
    link = f"udpout:127.0.0.1:{router.vehicle_port}"
    server = SitlServer(SitlConfig(mavlink=link, autopilot=autopilot, speedup=SPEEDUP)).start()
    try:
        yield server, companion, gcs
    finally:
        server.stop()
        router.stop()
        companion.close()
        gcs.close()
    assert server.error is None


def _ack_for(client: UdpClient, system_id: int, *params: float) -> Any:
    """Send DO_SET_MODE (or any COMMAND_LONG 176) from client; the ack addressed to it."""
    client.send(client.codec.command(176, *params))
    return client.wait_for("COMMAND_ACK", 3.0, lambda m: m.command == 176 and m.target_system == system_id)


def _position_at(client: UdpClient, t_s: float) -> Any:
    """The first LOCAL_POSITION_NED stamped at or after vehicle time t_s."""
    lpn = client.wait_for("LOCAL_POSITION_NED", 10.0, lambda m: m.time_boot_ms >= t_s * 1000.0)
    assert lpn is not None, f"no LOCAL_POSITION_NED at t = {t_s:.1f} s"
    return lpn


@pytest.mark.parametrize("rig", ["px4", "ardupilot"], indirect=True)
def test_a_ground_station_hold_during_offboard_is_reported_and_flown(
    rig: tuple[SitlServer, UdpClient, UdpClient],
) -> None:
    server, companion, gcs = rig
    flavour = server.config.autopilot
    modes = FLAVOURS[flavour]
    assert companion.wait_for("HEARTBEAT") is not None and gcs.wait_for("HEARTBEAT") is not None
    if flavour == "ardupilot":  # ArduPilot takes off and flies setpoints in GUIDED
        assert _ack_for(companion, 245, *OFFBOARD[flavour]).result == 0
    assert companion.command(400, 1).result == 0
    assert companion.command(22, NAN, NAN, NAN, NAN, NAN, NAN, NAN).result == 0
    assert companion.wait_for("LOCAL_POSITION_NED", 10.0, lambda m: m.z < -2.3) is not None, "no takeoff"

    stream = SetpointStream(companion).start()
    try:
        time.sleep(0.3)
        if flavour == "px4":
            assert _ack_for(companion, 245, *OFFBOARD[flavour]).result == 0
        offboard = modes.mode(modes.offboard_mode).custom_mode
        assert gcs.wait_for("HEARTBEAT", 3.0, lambda m: m.custom_mode == offboard) is not None
        # the setpoints are flown: the vehicle heads north
        assert gcs.wait_for("LOCAL_POSITION_NED", 10.0, lambda m: m.x > 5.0) is not None, "not offboard"

        assert _ack_for(gcs, 255, *HOLD[flavour]).result == 0
        hold = modes.mode(HOLD_NAME[flavour]).custom_mode
        beat = gcs.wait_for("HEARTBEAT", 3.0, lambda m: m.custom_mode == hold)
        assert beat is not None, "HEARTBEAT never reported the ground station's mode"
        assert beat.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        switched = server.status()
        # 4 vehicle seconds to brake (the hold stops it 1 s ahead), 2 more to show it stays: had the
        # setpoints still been flown, it would be near 60 m by then
        braked = _position_at(gcs, switched.t_s + 4.0)
        later = _position_at(gcs, switched.t_s + 6.0)
        end = server.status()
    finally:
        stream.stop()

    assert end.mode == HOLD_NAME[flavour] and end.armed
    inputs = ("setpoints_accepted", "setpoints_rejected")
    assert sum(end.protocol[k] for k in inputs) > sum(switched.protocol[k] for k in inputs) + 20  # streaming
    assert later.x < TARGET_NORTH_M / 2
    assert abs(later.x - braked.x) < 0.5 and math.hypot(later.vx, later.vy) < 0.3
    last = gcs.wait_for("HEARTBEAT", 3.0)
    assert last is not None and last.custom_mode == hold  # not taken back by the stream
