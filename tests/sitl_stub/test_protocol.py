"""The MAVLink protocol of the simulated vehicle, over in-memory bytes (no sockets)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_stub.modes import px4_custom_mode
from tests.sitl_stub.helpers import NAN, Client, acks, run, sim, takeoff

ACCEPTED, DENIED, UNSUPPORTED, TEMPORARILY_REJECTED = 0, 2, 3, 1


def kinds(client: Client, frames: list[bytes], kind: str) -> list[object]:
    return [m for m in client.parse(frames) if m.get_type() == kind]


def test_heartbeat_reports_flavour_armed_state_and_px4_mode() -> None:
    s, c = sim(), Client()
    hb = kinds(c, run(s, 1.1), "HEARTBEAT")
    assert len(hb) == 2  # 1 Hz, at t = 0 and t = 1 s
    first = hb[0]
    assert first.autopilot == mavlink2.MAV_AUTOPILOT_PX4 and first.type == mavlink2.MAV_TYPE_QUADROTOR
    assert first.custom_mode == 0x03040000 and not first.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    s.receive(c.command(400, 1))
    armed = kinds(c, run(s, 1.0), "HEARTBEAT")[-1]
    assert (
        armed.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        and armed.system_status == mavlink2.MAV_STATE_ACTIVE
    )


def test_ardupilot_heartbeat_uses_its_mode_numbers() -> None:
    s, c = sim(autopilot="ardupilot"), Client()
    assert acks(c, s.receive(c.command(176, 1, 4)))[0].result == ACCEPTED
    hb = kinds(c, run(s, 1.1), "HEARTBEAT")[-1]
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 4


def test_every_command_is_acknowledged_and_unknown_ones_are_unsupported() -> None:
    s, c = sim(), Client()
    for cmd in (31000, 12345, mavlink2.MAV_CMD_DO_DIGICAM_CONTROL, mavlink2.MAV_CMD_DO_SET_SERVO):
        ack = acks(c, s.receive(c.command(cmd)))
        assert [(a.command, a.result) for a in ack] == [(cmd, UNSUPPORTED)]
    bad = acks(c, s.receive(c.command(400, 7)))[0]
    assert bad.result == DENIED and s.protocol.counters.out_of_range == 1
    assert s.protocol.counters.commands_by_result == {UNSUPPORTED: 4, DENIED: 1}


def test_do_set_mode_px4_main_and_sub_modes() -> None:
    s, c = sim(), Client()
    takeoff(s, c)
    for main, sub, custom in (
        (4, 5, px4_custom_mode(4, 5)),
        (4, 6, px4_custom_mode(4, 6)),
        (4, 3, px4_custom_mode(4, 3)),
    ):
        assert acks(c, s.receive(c.command(176, 1 | 128, main, sub)))[0].result == ACCEPTED
        assert s.autopilot.mode.custom_mode == custom
    assert acks(c, s.receive(c.command(176, 1, 6)))[0].result == TEMPORARILY_REJECTED  # no setpoints
    assert acks(c, s.receive(c.command(176, 0, 4, 3)))[0].result == DENIED  # no CUSTOM_MODE_ENABLED
    assert acks(c, s.receive(c.command(176, 1, 2.5)))[0].result == DENIED  # not an integer
    assert acks(c, s.receive(c.command(176, 1, 3)))[0].result == DENIED  # POSCTL needs RC


def test_set_mode_message_is_acknowledged_too() -> None:
    s, c = sim(), Client()
    frames = s.receive(c.pack(mavlink2.MAVLink_set_mode_message(1, 1, px4_custom_mode(4, 6))))
    assert acks(c, frames, mavlink2.MAVLINK_MSG_ID_SET_MODE)[0].result == ACCEPTED
    assert s.autopilot.mode.name == "AUTO.LAND"


def test_request_message_and_capabilities() -> None:
    s, c = sim(), Client()
    out = c.parse(s.receive(c.command(512, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)))
    assert [m.get_type() for m in out] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert out[1].capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    home = c.parse(s.receive(c.command(512, mavlink2.MAVLINK_MSG_ID_HOME_POSITION)))
    assert home[1].get_type() == "HOME_POSITION" and home[1].latitude == round(47.397742e7)
    assert acks(c, s.receive(c.command(512, 9999)))[0].result == UNSUPPORTED
    caps = c.parse(s.receive(c.command(520, 1)))
    assert [m.get_type() for m in caps] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]


def test_set_and_get_message_interval_change_the_stream_in_simulated_time() -> None:
    s, c = sim(), Client()
    lpn = mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert acks(c, s.receive(c.command(511, lpn, 100_000)))[0].result == ACCEPTED  # 10 Hz
    run(s, 0.1)
    assert len(kinds(c, run(s, 2.0), "LOCAL_POSITION_NED")) == 20
    out = c.parse(s.receive(c.command(510, lpn)))
    assert out[1].get_type() == "MESSAGE_INTERVAL" and out[1].interval_us == 100_000
    s.receive(c.command(511, lpn, -1))
    assert kinds(c, run(s, 1.0), "LOCAL_POSITION_NED") == []
    assert acks(c, s.receive(c.command(511, lpn, 5)))[0].result == DENIED  # faster than 500 Hz
    assert acks(c, s.receive(c.command(511, 9999, 1e6)))[0].result == DENIED


def test_timestamps_are_simulated_time() -> None:
    s, c = sim(), Client()
    frames = run(s, 3.0)
    lpn = kinds(c, frames, "LOCAL_POSITION_NED")[-1]
    assert abs(lpn.time_boot_ms / 1000 - s.t_s) < 0.05
    sync = c.parse(s.receive(c.pack(mavlink2.MAVLink_timesync_message(0, 123))))[0]
    assert sync.ts1 == 123 and sync.tc1 == pytest.approx(s.t_s * 1e9, rel=1e-6)


def test_commands_for_another_system_are_ignored() -> None:
    s, c = sim(), Client()
    assert s.receive(c.command(400, 1, target=42)) == []
    assert not s.autopilot.armed and s.protocol.counters.not_for_us == 1


def test_setpoints_feed_offboard_and_bad_ones_are_counted() -> None:
    s, c = sim(), Client()
    takeoff(s, c)

    def target(mask: int, x: float) -> bytes:
        return c.pack(
            mavlink2.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, mask, x, 0.0, -3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            )
        )

    s.receive(target(0x0DF8, 2.0))
    assert acks(c, s.receive(c.command(176, 1, 6)))[0].result == ACCEPTED
    frames = s.receive(target(0x0DF8, math.nan))
    assert any("x:" in m.text for m in kinds(c, frames, "STATUSTEXT"))
    s.receive(target(0x0DF8 | 512, 2.0))
    for _ in range(20):
        s.receive(target(0x0DF8, 2.0))
        run(s, 0.1)
    counters = s.protocol.counters
    assert counters.setpoints_accepted == 21 and counters.setpoints_rejected == 2
    assert s.vehicle.pos_ned_m[0] > 1.0 and s.autopilot.mode.name == "OFFBOARD"


def test_command_int_set_home_and_px4_takeoff_altitude_is_amsl() -> None:
    s, c = sim(), Client()
    lat, lon = 47.3978, 8.5457
    msg = mavlink2.MAVLink_command_int_message(
        1, 1, 6, 179, 0, 0, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), 490.0
    )
    assert acks(c, s.receive(c.pack(msg)))[0].result == ACCEPTED
    assert s.autopilot.home_ned_m[0] == pytest.approx(6.45, abs=0.1) and s.autopilot.home_ned_m[
        2
    ] == pytest.approx(-2)
    s2 = sim()
    s2.receive(c.command(400, 1))
    assert acks(c, s2.receive(c.command(22, NAN, NAN, NAN, NAN, NAN, NAN, 488.0 + 4.0)))[0].result == ACCEPTED
    run(s2, 8.0)
    assert s2.vehicle.altitude_m == pytest.approx(4.0, abs=0.05)


def test_ping_is_answered() -> None:
    s, c = sim(), Client()
    pong = c.parse(s.receive(c.pack(mavlink2.MAVLink_ping_message(77, 5, 0, 0))))
    assert [(m.get_type(), m.seq, m.target_system) for m in pong] == [("PING", 5, 255)]


def test_sys_status_health_bits_follow_gps_and_arming_checks() -> None:
    from dataclasses import replace

    from sitl_stub.config import SitlConfig, VehicleModels
    from sitl_stub.simulation import Simulation

    models = VehicleModels()
    models = replace(models, autopilot=replace(models.autopilot, gps_ready_after_s=2.0))
    s, c = Simulation(SitlConfig(models=models)), Client()
    early = kinds(c, run(s, 1.0), "SYS_STATUS")[-1]
    assert not early.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    assert not early.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    assert acks(c, s.receive(c.command(400, 1)))[0].result == DENIED
    late = kinds(c, run(s, 2.0), "SYS_STATUS")[-1]
    assert late.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    assert late.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    gps = kinds(c, run(s, 0.5), "GPS_RAW_INT")[-1]
    assert gps.fix_type == 3 and gps.lat == round(47.397742e7)
