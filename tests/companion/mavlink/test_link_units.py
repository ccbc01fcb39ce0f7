"""The link layer's pure parts: modes, clock, health, telemetry folding, codec, tlog, commands."""

from __future__ import annotations

import asyncio
import math
import os
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.mavlink import Autopilot, CommandError, LinkCounters, LinkEvent
from companion.mavlink.clock import VehicleClock, stamp_of
from companion.mavlink.codec import MavlinkCodec, mavlink2, signing_timestamp_now
from companion.mavlink.commands import CommandChannel
from companion.mavlink.health import LinkMonitor, LinkStatus
from companion.mavlink.modes import custom_mode_of, mode_name, mode_params, px4_custom_mode
from companion.mavlink.signing import load_signing_key
from companion.mavlink.telemetry import TelemetryTracker
from companion.mavlink.tlog import TlogWriter


def _vehicle_codec(key: bytes | None = None) -> MavlinkCodec:
    return MavlinkCodec(1, 1, LinkCounters(), key)


def _heartbeat(autopilot: int = 12, custom_mode: int = px4_custom_mode(4, 3), base_mode: int = 1) -> Any:
    return mavlink2.MAVLink_heartbeat_message(2, autopilot, base_mode, custom_mode, 3, 3)


# ---------------------------------------------------------------------- modes
def test_px4_modes_round_trip_through_names_and_do_set_mode_params() -> None:
    assert mode_name(Autopilot.PX4, 0x03040000) == "AUTO.LOITER"
    assert mode_name(Autopilot.PX4, 0x00060000) == "OFFBOARD"
    assert mode_params(Autopilot.PX4, "OFFBOARD", armed=True) == (129.0, 6.0, 0.0)
    assert mode_params(Autopilot.PX4, "AUTO.LAND", armed=False) == (1.0, 4.0, 6.0)
    for name in ("AUTO.TAKEOFF", "AUTO.RTL", "POSCTL", "OFFBOARD"):
        assert mode_name(Autopilot.PX4, custom_mode_of(Autopilot.PX4, name)) == name


def test_ardupilot_modes_and_unknown_values_stay_readable() -> None:
    assert mode_name(Autopilot.ARDUPILOT, 4) == "GUIDED"
    assert mode_params(Autopilot.ARDUPILOT, "BRAKE", armed=True) == (129.0, 17.0, 0.0)
    assert mode_name(Autopilot.ARDUPILOT, 99) == "MODE_99"
    assert mode_name(Autopilot.PX4, 0x00630000).startswith("PX4_MODE_")


@pytest.mark.parametrize(("autopilot", "name"), [(Autopilot.PX4, "GUIDED"), (Autopilot.PX4, "AUTO.NOPE"),
                                                 (Autopilot.ARDUPILOT, "OFFBOARD")])
def test_unknown_mode_names_are_errors_naming_the_mode(autopilot: Autopilot, name: str) -> None:
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        mode_params(autopilot, name, armed=False)


# ---------------------------------------------------------------------- clock
@settings(max_examples=40, deadline=None)
@given(rate=st.floats(0.2, 50.0), jitter=st.lists(st.floats(0.0, 0.004), min_size=200, max_size=200),
       boot_s=st.floats(0.0, 1e5))
def test_clock_measures_rate_and_tracks_the_least_delayed_stamp(rate: float, jitter: list[float],
                                                                boot_s: float) -> None:
    clock = VehicleClock()
    for i, delay in enumerate(jitter):  # a 40 Hz stream, each message late by 0..4 ms
        wall = 100.0 + i * 0.025
        clock.observe(boot_s + rate * (wall - 100.0), wall + delay)
    assert clock.rate == pytest.approx(rate, rel=0.01)
    wall_now = 100.0 + 200 * 0.025
    truth = boot_s + rate * (wall_now - 100.0)
    assert clock.now_s(wall_now) == pytest.approx(truth, abs=rate * 0.0045 + 1e-6)


def test_clock_is_monotonic_until_the_vehicle_restarts() -> None:
    clock = VehicleClock()
    assert clock.now_s(5.0) == 0.0 and not clock.synced
    for i in range(40):
        clock.observe(10.0 + i * 0.1, i * 0.1)
    ahead = clock.now_s(3.95)
    clock.observe(13.0, 3.96)  # a late message: the estimate holds instead of stepping back
    assert clock.now_s(3.96) >= ahead
    assert clock.observe(0.2, 4.0) is True  # stamps restarted near 0: a reboot
    assert clock.resets == 1 and clock.now_s(4.0) == pytest.approx(0.2)
    assert clock.rate == pytest.approx(1.0)  # the last rate is kept as the prior


def test_clock_ignores_bad_stamps_and_rejects_bad_parameters() -> None:
    clock = VehicleClock()
    assert clock.observe(math.nan, 1.0) is False and clock.observe(-1.0, 1.0) is False and not clock.synced
    with pytest.raises(ValueError, match="window_s"):
        VehicleClock(window_s=0.0)
    with pytest.raises(ValueError, match="min_fit_span_s"):
        VehicleClock(window_s=1.0, min_fit_span_s=2.0)


def test_stamps_come_from_time_boot_ms_or_boot_relative_time_usec() -> None:
    assert stamp_of(mavlink2.MAVLink_attitude_message(1500, 0, 0, 0, 0, 0, 0)) == 1.5
    imu = mavlink2.MAVLink_highres_imu_message(2_000_000, *([0.0] * 13), 0, 0)
    assert stamp_of(imu) == 2.0
    imu.time_usec = 1_700_000_000_000_000  # UNIX epoch, not boot time
    assert stamp_of(imu) is None
    assert stamp_of(_heartbeat()) is None
    old = mavlink2.MAVLink_home_position_message(0, 0, 0, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 5_000_000)
    assert stamp_of(old) is None  # stamped when home was set, not now: never fed to the clock


def test_after_a_link_gap_any_step_back_is_a_restart() -> None:
    clock = VehicleClock()
    for i in range(20):
        clock.observe(0.1 + i * 0.04, i * 0.04)  # the vehicle had been up < 1 s
    clock.expect_discontinuity()
    assert clock.observe(0.9, 5.0) is False  # ahead: the same vehicle, link back
    clock.expect_discontinuity()
    assert clock.observe(0.3, 9.0) is True and clock.now_s(9.0) == pytest.approx(0.3)


# ---------------------------------------------------------------------- health
def test_link_monitor_connected_lost_reconnected() -> None:
    mon = LinkMonitor(timeout_s=3.0)
    assert mon.check(100.0) is None and mon.status is LinkStatus.WAITING
    assert mon.heartbeat(1.0) is LinkEvent.CONNECTED
    assert mon.heartbeat(2.0) is None and mon.check(4.9) is None
    assert mon.check(5.1) is LinkEvent.LOST and mon.status is LinkStatus.DOWN
    assert mon.check(9.0) is None  # LOST once
    assert mon.heartbeat(9.5) is LinkEvent.RECONNECTED and mon.silence_s(10.0) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="heartbeat_timeout_s"):
        LinkMonitor(0.0)


# ---------------------------------------------------------------------- telemetry
def test_tracker_folds_messages_into_an_immutable_snapshot() -> None:
    tr = TelemetryTracker()
    before = tr.state
    tr.update(_heartbeat(base_mode=129), 10.0, 0.0)
    tr.update(mavlink2.MAVLink_local_position_ned_message(2000, 1, 2, -3, 0.5, 0, -1), 10.1, 2.0, 2.0)
    tr.update(mavlink2.MAVLink_extended_sys_state_message(0, 2), 10.2, 2.1)
    home = mavlink2.MAVLink_home_position_message(0, 0, 488_000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0)
    tr.update(home, 10.2, 2.1)
    s = tr.state
    assert before.autopilot is None and before.mode_name == ""
    assert (s.autopilot, s.armed, s.mode_name) == (Autopilot.PX4, True, "AUTO.LOITER")
    assert s.last_heartbeat_wall_s == 10.0 and s.t_vehicle_s == 2.0
    assert s.position_ned_m == (1.0, 2.0, -3.0) and s.velocity_ned_m_s == (0.5, 0.0, -1.0)
    assert (s.landed, s.in_air, s.home_set, s.home_alt_amsl_m) == (False, True, True, 488.0)


def test_tracker_energy_from_reported_hj_or_integrated_power() -> None:
    tr = TelemetryTracker()
    for i in range(11):  # 16 V * 10 A = 160 W for 10 s of vehicle time
        sys_status = mavlink2.MAVLink_sys_status_message(0, 0, 0, 0, 16000, 1000, 80, 0, 0, 0, 0, 0, 0)
        tr.update(sys_status, 0.0, float(i))
    s = tr.state
    assert (s.battery_voltage_v, s.battery_current_a, s.battery_remaining_pct) == (16.0, 10.0, 80.0)
    assert s.battery_consumed_j == pytest.approx(1600.0)
    cells = [4000] * 4 + [65535] * 6
    battery = mavlink2.MAVLink_battery_status_message(0, 0, 0, 0, cells, 900, 100, 52, 70, 0, 1, [0] * 4,
                                                      0, 0)
    tr.update(battery, 0.0, 11.0)
    s = tr.state
    assert s.battery_consumed_j == 5200.0 and s.battery_voltage_v == pytest.approx(16.0)
    assert s.battery_remaining_pct == 70.0


# ---------------------------------------------------------------------- codec + signing
def test_codec_round_trip_counts_garbage_and_truncation() -> None:
    ours = MavlinkCodec(245, 191, LinkCounters())
    vehicle = _vehicle_codec()
    frame = vehicle.encode(_heartbeat())
    msgs = ours.decode(frame + frame)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "HEARTBEAT"] and msgs[0].get_srcSystem() == 1
    assert ours.decode(frame[:-3]) == [] and (ours.counters.truncated, ours.counters.bad_data) == (1, 0)
    assert ours.decode(b"\x00garbage" + bytes(30)) == [] and ours.counters.bad_data >= 1
    corrupt = bytearray(frame)
    corrupt[12] ^= 0xFF
    assert ours.decode(bytes(corrupt)) == []
    assert [m.get_type() for m in ours.decode(frame)] == ["HEARTBEAT"]  # a clean datagram after the junk
    stream_half = ours.decode(frame[:7], datagram=False)
    assert stream_half == [] and len(ours.decode(frame[7:], datagram=False)) == 1


def test_signing_accepts_the_right_key_and_counts_the_rest(tmp_path: Path) -> None:
    key = os.urandom(32)
    (tmp_path / "k.bin").write_bytes(key)
    (tmp_path / "k.hex").write_text(key.hex() + "\n")
    assert load_signing_key(tmp_path / "k.bin") == key == load_signing_key(tmp_path / "k.hex")
    ours = MavlinkCodec(245, 191, LinkCounters(), key)
    signed = _vehicle_codec(key).encode(_heartbeat())
    assert len(ours.decode(signed)) == 1
    assert ours.decode(_vehicle_codec(os.urandom(32)).encode(_heartbeat())) == []
    assert ours.decode(_vehicle_codec().encode(_heartbeat())) == []
    assert (ours.counters.bad_signature, ours.counters.unsigned_rejected, ours.counters.bad_data) == (1, 1, 0)
    lenient = MavlinkCodec(245, 191, LinkCounters(), key, accept_unsigned=True)
    assert len(lenient.decode(_vehicle_codec().encode(_heartbeat()))) == 1
    out = ours.encode(_heartbeat())
    assert out[2] & 0x01  # MAVLINK_IFLAG_SIGNED


def test_signing_timestamps_follow_the_wall_clock_and_keep_increasing() -> None:
    codec = MavlinkCodec(245, 191, LinkCounters(), os.urandom(32))
    codec._mav.signing.timestamp -= 360_000_000  # as if an hour of sending had let it fall behind

    def stamp(frame: bytes) -> int:
        return int.from_bytes(frame[-12:-6], "little")

    first = stamp(codec.encode(_heartbeat()))
    assert abs(first - signing_timestamp_now()) < 100_000  # within 1 s of now
    stamps = [stamp(codec.encode(_heartbeat())) for _ in range(50)]
    assert all(b > a for a, b in zip([first, *stamps], stamps, strict=False))


@pytest.mark.parametrize(("content", "why"), [(b"short", "expected 32 raw bytes"),
                                             (b"z" * 64, "64 hex digits")])
def test_bad_signing_key_files_are_errors_naming_the_file(tmp_path: Path, content: bytes, why: str) -> None:
    path = tmp_path / "key"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=why) as info:
        load_signing_key(path)
    assert str(path) in str(info.value)
    with pytest.raises(ValueError, match="cannot read"):
        load_signing_key(tmp_path / "missing")


# ---------------------------------------------------------------------- tlog
def test_tlog_reads_back_with_pymavlink_with_increasing_stamps(tmp_path: Path) -> None:
    from pymavlink import mavutil

    path = tmp_path / "flight.tlog"
    tlog = TlogWriter(path, clock=lambda: 1_700_000_000.0)  # a frozen clock: stamps must still increase
    vehicle = _vehicle_codec()
    for i in range(5):
        tlog.write(vehicle.encode(_heartbeat()))
        tlog.write(vehicle.encode(mavlink2.MAVLink_attitude_message(i * 100, 0, 0, 0.1 * i, 0, 0, 0)))
    tlog.close()
    tlog.close()  # idempotent
    tlog.write(b"ignored after close")
    log = mavutil.mavlink_connection(str(path))
    seen = []
    while (m := log.recv_match()) is not None:
        seen.append((m.get_type(), m._timestamp))
    assert [t for t, _ in seen] == ["HEARTBEAT", "ATTITUDE"] * 5
    stamps = [s for _, s in seen]
    assert stamps == sorted(stamps) and len(set(stamps)) == 10 and stamps[0] == pytest.approx(1_700_000_000.0)
    with pytest.raises(ValueError, match="does not exist"):
        TlogWriter(tmp_path / "no" / "such.tlog")


# ---------------------------------------------------------------------- commands (in memory)
class _LoopbackVehicle:
    """Answers COMMAND_LONGs in memory after `silent` attempts, with a fixed result."""

    def __init__(self, result: int, silent: int = 0, progress: int = 0) -> None:
        self.result, self.silent, self.progress = result, silent, progress
        self.sent: list[Any] = []
        self.channel: CommandChannel | None = None

    def send(self, msg: Any) -> None:
        self.sent.append(msg)
        if len(self.sent) <= self.silent:
            return
        loop = asyncio.get_running_loop()
        assert self.channel is not None
        for i in range(self.progress):
            ack = mavlink2.MAVLink_command_ack_message(msg.command, 5, 10 * i, 0, 245, 191)
            loop.call_later(0.03 * (i + 1), self.channel.on_ack, ack)
        ack = mavlink2.MAVLink_command_ack_message(msg.command, self.result, 0, 0, 245, 191)
        loop.call_later(0.03 * (self.progress + 1), self.channel.on_ack, ack)


def _channel(vehicle: _LoopbackVehicle) -> CommandChannel:
    ch = CommandChannel(vehicle.send, LinkCounters(), "test://vehicle")
    vehicle.channel = ch
    return ch


def test_commands_retry_through_silence_and_wait_through_progress() -> None:
    async def go() -> None:
        v = _LoopbackVehicle(result=0, silent=2)
        ch = _channel(v)
        assert await ch.command_long((1, 1), 400, (1.0,), retries=3, timeout_s=0.05) == 0
        assert [m.confirmation for m in v.sent] == [0, 1, 2]
        slow = _LoopbackVehicle(result=0, progress=4)  # 150 ms of IN_PROGRESS, 40 ms timeout
        assert await _channel(slow).command_long((1, 1), 42, (), retries=0, timeout_s=0.04) == 0
        assert len(slow.sent) == 1

    asyncio.run(go())


def test_command_refusals_and_timeouts_raise_command_error() -> None:
    async def go() -> None:
        ch = _channel(_LoopbackVehicle(result=3))
        with pytest.raises(CommandError) as info:
            await ch.command_long((1, 1), 31010, (), timeout_s=0.2)
        assert info.value.result == 3 and "UNSUPPORTED" in str(info.value)
        assert "MAV_CMD_USER_1" in str(info.value)
        assert await ch.command_long((1, 1), 31010, (), timeout_s=0.2, check=False) == 3
        dead = _LoopbackVehicle(result=0, silent=100)
        with pytest.raises(CommandError) as info:
            await _channel(dead).command_long((1, 1), 400, (1.0,), retries=2, timeout_s=0.02)
        assert info.value.result is None and info.value.attempts == 3
        assert "no COMMAND_ACK after 3" in str(info.value)
        for bad, match in (((1.0,) * 8, "7 params"), (("x",), "param1")):
            with pytest.raises(ValueError, match=match):
                await ch.command_long((1, 1), 400, bad)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="retries"):
            await ch.command_long((1, 1), 400, (), retries=-1)

    asyncio.run(go())
