"""The tlog's vehicle-time stamps (pure, fake clocks): wall time until the vehicle clock is known, then the
vehicle's seconds (a 5x SITL log spans the flight's true duration), never decreasing, across a restart."""

from __future__ import annotations

from pathlib import Path

from pymavlink import mavutil

from companion.mavlink.codec import mavlink2
from companion.mavlink.tlog import TlogWriter, VehicleTimeStamps


class Clocks:
    def __init__(self) -> None:
        self.mono_s = 100.0
        self.vehicle_s = 0.0


def test_stamps_follow_the_vehicle_clock() -> None:
    c = Clocks()
    stamps = VehicleTimeStamps(wall=lambda: 1_000_000.0, monotonic=lambda: c.mono_s)
    stamps.bind(lambda: c.vehicle_s)
    c.mono_s += 2.0
    assert stamps() == 1_000_002.0  # vehicle time unknown: wall time
    c.vehicle_s = 50.0
    assert stamps() == 1_000_002.0  # anchored where the stamps were
    c.mono_s += 1.0
    c.vehicle_s = 55.0  # 5x: five vehicle seconds per wall second
    assert stamps() == 1_000_007.0
    c.vehicle_s = 3.0  # the vehicle restarted: its clock went back
    assert stamps() == 1_000_007.0
    c.vehicle_s = 4.5
    assert stamps() == 1_000_008.5
    c.vehicle_s = 0.0  # unknown again: no step back
    assert stamps() == 1_000_008.5


def test_a_tlog_written_at_5x_spans_vehicle_time(tmp_path: Path) -> None:
    c = Clocks()
    stamps = VehicleTimeStamps(wall=lambda: 1_700_000_000.0, monotonic=lambda: c.mono_s)
    stamps.bind(lambda: c.vehicle_s)
    path = tmp_path / "flight.tlog"
    writer = TlogWriter(path, clock=stamps)
    mav = mavlink2.MAVLink(None, srcSystem=245, srcComponent=191)
    for k in range(11):
        c.mono_s += 1.0
        c.vehicle_s = 10.0 + 5.0 * k  # 10 wall s, 50 vehicle s
        writer.write(mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3).pack(mav))
    writer.close()
    log = mavutil.mavlink_connection(str(path))
    times = []
    while (m := log.recv_match(type="HEARTBEAT")) is not None:
        times.append(m._timestamp)
    log.close()
    assert len(times) == 11 and abs((times[-1] - times[0]) - 50.0) < 1e-3
