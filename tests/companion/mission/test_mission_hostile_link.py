"""A whole SITL mission while a hostile sender floods the daemon's udpin port (issue 21, finding 3).

Half of the flood claims to be the vehicle (system 1, component 1): heartbeats of another
autopilot, a pilot's mode, a disarmed vehicle, SYSTEM_TIME and ATTITUDE going back, a landing, a
position far away; the other half is garbage and frames of other systems. It starts once the
vehicle is armed (before that, on an unsigned link, whoever speaks first would be the vehicle:
signing is what closes that). The mission must fly as if the flood were not there: it lands, exit
0, nothing the spoofer said is believed and not one of the daemon's datagrams reaches it.
"""

from __future__ import annotations

import json
import os
import random
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from companion.mavlink.codec import MavlinkCodec, mavlink2
from companion.mavlink.values import LinkCounters
from tests.companion.mission.sitl_fixtures import MissionRig

pytestmark = [pytest.mark.integration, pytest.mark.slow]
FLOOD_PER_S = 1000


class Flood:
    """A hostile UDP sender on its own loopback socket; counts what it sent and what came back."""

    def __init__(self, rig: MissionRig, seed: int = 21) -> None:
        self.rig = rig
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.sent = 0
        self.received = 0
        self._rng = random.Random(seed)
        self._spoof = MavlinkCodec(1, 1, LinkCounters())
        self._other = MavlinkCodec(7, 1, LinkCounters())
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _frames(self, t_ms: int) -> list[bytes]:
        r, s = self._rng, self._spoof
        back_ms = max(t_ms - r.randint(2_000, 60_000), 0)
        return [
            s.encode(mavlink2.MAVLink_heartbeat_message(2, 3, 0, 3197958169, 4, 3)),  # ArduPilot, odd mode
            s.encode(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 3 << 16, 4, 3)),  # PX4 POSCTL, disarmed
            s.encode(mavlink2.MAVLink_heartbeat_message(2, 12, 129, (4 << 16) | (6 << 24), 4, 3)),  # LAND
            s.encode(mavlink2.MAVLink_system_time_message(0, back_ms)),
            s.encode(mavlink2.MAVLink_attitude_message(back_ms, 0, 0, 2.0, 0, 0, 0)),
            s.encode(mavlink2.MAVLink_extended_sys_state_message(0, 1)),
            s.encode(mavlink2.MAVLink_local_position_ned_message(t_ms, 900.0, -900.0, -1.0, 0, 0, 0)),
            s.encode(mavlink2.MAVLink_command_ack_message(400, 0, 0, 0, 245, 191)),
            self._other.encode(mavlink2.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3)),
            bytes(r.getrandbits(8) for _ in range(r.randint(1, 80))),
        ]

    def _run(self) -> None:
        while not self._stop.is_set() and not self.rig.server.status().armed:
            time.sleep(0.02)
        dest = ("127.0.0.1", self.rig.mav_port)
        while not self._stop.is_set():
            t0 = time.monotonic()
            t_ms = int(self.rig.server.sim.t_s * 1000)
            batch = self._frames(t_ms)  # 8 of its 16 claim system 1 component 1
            batch += [bytes([self._rng.getrandbits(8)]) * 30 for _ in range(6)]
            for frame in batch:
                try:
                    self.sock.sendto(frame, dest)
                    self.sent += 1
                except OSError:
                    pass
            self._drain()
            time.sleep(max(len(batch) / FLOOD_PER_S - (time.monotonic() - t0), 0.0))

    def _drain(self) -> None:
        while True:
            try:
                self.sock.recvfrom(65535)
            except (BlockingIOError, OSError):
                return
            self.received += 1

    def __enter__(self) -> Flood:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(10)
        time.sleep(0.2)
        self._drain()
        self.sock.close()


@pytest.fixture(params=["unsigned", "signed"])
def rig(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[MissionRig]:
    with MissionRig(tmp_path, signing_key=os.urandom(32) if request.param == "signed" else None) as r:
        yield r


def test_a_flooding_spoofer_changes_nothing(rig: MissionRig) -> None:
    with Flood(rig) as flood:
        proc = rig.run_daemon()
    out = proc.stdout
    assert proc.returncode == 0, out[-3000:]
    report = json.loads((rig.log_dir / "report.json").read_text())
    assert report["outcome"] in ("returned_on_reserve", "completed"), report["reason"]
    assert [t["to"] for t in report["transitions"]][-3:] == ["landing", "disarming", "done"]
    status = rig.server.status()
    assert not status.armed and status.landed_state == 1 and status.failsafe == "none"
    link = report["link"]
    assert flood.sent > 5_000
    assert link["foreign_address"] > 0.5 * flood.sent  # (rest: kernel drops, or after it left)
    assert flood.received == 0  # 0 of the daemon's datagrams went to the spoofer
    assert link["vehicle_reboots"] == 0 and link["foreign"] == 0  # 0 spoofed frames followed
    assert report["mission"]["autopilot"] == "px4"
    assert out.count("MAVLink signing is off") == (0 if rig.signing_key else 1)  # warned once, at discovery
    for said in ("autopilot changed", "clock went back", "switched to", "taken_over"):
        assert said not in out, said
    if rig.signing_key is not None:
        assert status.link["bad_signature"] + status.link["unsigned_rejected"] == 0  # the daemon's all pass
    kind = "signed" if rig.signing_key else "unsigned"
    print(f"flood ({kind}): {flood.sent} datagrams sent, {link['foreign_address']} dropped unread, "
          f"{flood.received} daemon datagrams reached the spoofer; largest setpoint gap "
          f"{report['setpoints']['max_gap_s'] * 1e3:.0f} ms (vehicle time)")
