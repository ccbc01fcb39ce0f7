"""End to end: SITL stub + camera + ``companion run`` over real UDP and Zenoh on loopback, a whole mission.

The SITL runs in this process (so the test can read the vehicle's own clock at every setpoint
it receives); the daemon runs as ``python -m companion run`` in a subprocess, exactly as on a
companion computer. While the vehicle searches, the test injects bad detections on the
camera's key. Everything asserted is a vehicle-time or logged fact, never a wall-clock speed.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.core.belief import BeliefMap
from companion.core.detections import decode, encode
from companion.mission.core.checkpoint import load_checkpoint
from companion.mission.core.detections_intake import read_record
from companion.mission.outputs.mission_log import read_log
from companion.mission.outputs.status import decode_status
from companion.net.zenoh_session import open_session
from companion.worlds import World
from tests.companion.mission.mission_helpers import SMALL_GRID, frame
from tests.companion.mission.sitl_fixtures import MissionRig
from tests.conftest import free_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]
NOMINAL = [
    "preflight",
    "arming",
    "taking_off",
    "starting_offboard",
    "transit",
    "searching",
    "returning",
    "landing",
    "disarming",
    "done",
]


def _bad_detections(t_s: float) -> dict[str, list[bytes]]:
    """One of each kind of bad frame, all claiming strong positive readings (they would move the belief)."""
    good = {"t_s": t_s, "z": 1, "u": 0.01}
    other_grid = type(SMALL_GRID)((12, 12), 3.0, SMALL_GRID.origin_ne_m)
    return {
        "malformed": [b"\x00garbage", encode(frame(**good))[:-7]],
        "wrong_vehicle": [encode(frame(vehicle_id="uav9", **good))],
        "wrong_grid": [encode(frame(other_grid, **good))],
        "stale": [encode(frame(t_s=t_s - 60.0, z=1, u=0.01))],
        "future": [encode(frame(t_s=t_s + 60.0, z=1, u=0.01))],
        "out_of_area": [encode(frame(pose_ne_m=(-60.0, -60.0), cells=np.array([[0, 0]]), **good))],
    }


def _inject_when_searching(
    rig: MissionRig, zenoh_port: int, sent: dict[str, int], stop: threading.Event
) -> None:
    """Follow the live status; once searching, publish the bad frames on the detections key."""
    state: list[str] = []
    with open_session(connect=[f"tcp/127.0.0.1:{zenoh_port}"]) as z:
        sub = z.declare_subscriber(
            "uav/uav1/mission/status", lambda s: state.append(decode_status(s.payload.to_bytes()).state)
        )
        pub = z.declare_publisher("uav/uav1/detections")
        while not stop.is_set() and "searching" not in state:
            time.sleep(0.05)
        time.sleep(0.3)
        if not stop.is_set():
            for reason, payloads in _bad_detections(rig.server.sim.t_s).items():
                for p in payloads:
                    pub.put(p)
                    sent[reason] = sent.get(reason, 0) + 1
        pub.undeclare()
        sub.undeclare()


# The e2e test asserts gaps of at most 100 ms of vehicle time, i.e. 100 / K ms of wall time. At
# K = 4 (the rig's default) a clean CI clone saw 106 ms once, with two training processes
# loading both cores; at K = 2 the same guarantee leaves 50 ms of wall-time slack.
E2E_SPEEDUP = 2.0
# The bound is on what the daemon adds: a virtual machine can freeze every thread of a process
# for tens of milliseconds (a busy loop on an idle 2-core VM here saw 50 ms; 1 ms sleeps at
# realtime priority overshot by 20 ms). A probe process at realtime priority measures the longest
# such freeze during the mission, and the allowance grows by it (in vehicle time), capped at
# half of PX4's default offboard-loss timeout (COM_OF_LOSS_T = 1 s).
GAP_BOUND_S, GAP_CAP_S = 0.1, 0.5
_PROBE = """
import os, sys, time
try:
    os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(10))
except (AttributeError, PermissionError, OSError):
    pass
stop, worst, lost = sys.argv[1], 0.0, 0.0
last = time.perf_counter()
while not os.path.exists(stop):
    time.sleep(0.002)
    now = time.perf_counter()
    late = now - last - 0.002
    worst = max(worst, late)
    lost += late if late > 0.005 else 0.0
    last = now
print(worst, lost, flush=True)
"""


class StallProbe:
    """The longest freeze and the total time lost to freezes over 5 ms (s, wall time) that a
    realtime-priority process saw while the probe ran."""

    def __init__(self, folder: Path) -> None:
        self.stop_file = folder / "probe.stop"
        self.proc = subprocess.Popen([sys.executable, "-c", _PROBE, str(self.stop_file)],
                                     stdout=subprocess.PIPE, text=True)

    def result(self) -> tuple[float, float]:
        self.stop_file.write_text("stop")
        out, _ = self.proc.communicate(timeout=10)
        worst, lost = out.split()
        return float(worst), float(lost)


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[MissionRig]:
    with MissionRig(tmp_path, speedup=E2E_SPEEDUP) as r:
        yield r


def test_whole_mission_at_speedup(rig: MissionRig) -> None:
    sent: dict[str, int] = {}
    stop = threading.Event()
    injector = threading.Thread(
        target=_inject_when_searching, args=(rig, rig.zenoh_port, sent, stop), daemon=True
    )
    injector.start()
    probe = StallProbe(rig.folder)
    try:
        proc = rig.run_daemon()
    finally:
        stop.set()
        injector.join(10)
        stall_s, lost_s = probe.result()
    assert proc.returncode == 0, proc.stdout[-3000:]
    report = json.loads((rig.log_dir / "report.json").read_text())
    _assert_flight(rig, report, stall_s, lost_s)
    _assert_detections(rig, report, sent)
    _assert_outputs(rig, report)


def _assert_flight(rig: MissionRig, report: dict[str, Any], stall_s: float, lost_s: float) -> None:
    assert report["outcome"] in ("returned_on_reserve", "completed"), report["reason"]
    assert [t["to"] for t in report["transitions"]] == NOMINAL
    status = rig.server.status()
    assert not status.armed and status.landed_state == 1  # the vehicle itself says: landed, disarmed
    assert report["vehicle"]["landed"] is True and report["vehicle"]["armed"] is False
    assert report["search"]["targets_found"] > 0
    energy = report["energy"]
    # the reserve is what is left on the ground, after the landing (it used to hold only over home)
    assert energy["reserve_held"] is True and energy["left_on_ground_j"] >= energy["reserve_j"]
    assert energy["reserve_held_at_end"] is True and energy["left_at_home_j"] > energy["left_on_ground_j"]
    assert energy["min_margin_j"] >= 0  # no primitive was ever committed into the reserve
    # no setpoint gap over 100 ms of vehicle time (+ the machine's own freezes), as the daemon sent them
    bound = min(GAP_BOUND_S + stall_s * E2E_SPEEDUP, GAP_CAP_S)
    assert report["setpoints"]["max_gap_s"] <= bound, (report["setpoints"], f"machine stall {stall_s:.3f} s")
    # ... and as they reached the vehicle: their stamps, and their number over the vehicle's own offboard time
    stamps = np.asarray(rig.setpoint_stamps_s)
    arrivals = np.asarray(rig.setpoint_arrivals_s)
    assert stamps.size == arrivals.size > 1000
    assert float(np.diff(stamps).max()) <= bound
    # 95 % of 50 Hz over the offboard time, less the vehicle time the machine itself stood still
    frozen = lost_s * E2E_SPEEDUP
    want = 0.95 * 50.0 * (arrivals[-1] - arrivals[0] - frozen)
    assert arrivals.size >= want, f"machine froze {lost_s:.3f} s"
    assert status.failsafe == "none" and report["planner"]["late"] == 0


def _assert_detections(rig: MissionRig, report: dict[str, Any], sent: dict[str, int]) -> None:
    det = report["detections"]
    assert sent and sum(sent.values()) == 7
    for reason in ("malformed", "wrong_vehicle", "wrong_grid", "stale", "future"):
        assert det["rejected"][reason] == sent[reason], (reason, det)
    assert det["rejected"]["out_of_area"] >= sent["out_of_area"]
    assert det["fused"] > 10 and det["bridge_dropped"] == 0
    # the belief is exactly the prior plus the fused frames: replaying the record reproduces it
    fused = read_record(rig.log_dir / "detections.rec")
    assert len(fused) == det["fused"]
    assert all(decode(p).vehicle_id == "uav1" and decode(p).camera_id == "down0" for p in fused)
    world: World = rig.world
    replay = BeliefMap(world.grid, world.prior, 0.95, world.no_fly)
    from companion.core.sensor import log_odds_delta

    for p in fused:
        m = decode(p)
        replay.update_log_odds(m.cells, log_odds_delta(m.z, m.error_rate))
    final = load_checkpoint(rig.log_dir / "checkpoint.npz").belief
    assert np.array_equal(final.log_odds, replay.log_odds)


def _assert_outputs(rig: MissionRig, report: dict[str, Any]) -> None:
    from pymavlink import mavutil

    tlog = mavutil.mavlink_connection(str(rig.log_dir / "flight.tlog"))
    types: set[str] = set()
    while (msg := tlog.recv_match()) is not None:
        types.add(msg.get_type())
    tlog.close()
    assert {
        "HEARTBEAT",
        "SET_POSITION_TARGET_LOCAL_NED",
        "COMMAND_LONG",
        "COMMAND_ACK",
        "LOCAL_POSITION_NED",
    } <= types
    events = read_log(rig.log_dir / "mission.jsonl")
    kinds = {e["event"] for e in events}
    assert {"startup", "transition", "decision", "checkpoint", "detection_rejected", "outcome"} <= kinds
    assert sum(e["event"] == "decision" for e in events) == report["decisions"] > 3
    assert (rig.log_dir / "report.png").stat().st_size > 10_000
    assert "targets found" in rig.last_stdout


def test_run_refuses_a_bad_connection_url(tmp_path: Path) -> None:
    from tests.companion.mission.mission_helpers import write_mission

    mission = write_mission(tmp_path)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "companion",
            "run",
            "--connection",
            "carrier-pigeon:home",
            "--config",
            str(mission),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "carrier-pigeon:home" in proc.stderr


def test_discovery_timeout_is_a_failed_mission_with_a_report(tmp_path: Path) -> None:
    from tests.companion.mission.mission_helpers import write_mission

    port = free_port(socket.SOCK_DGRAM)
    mission = write_mission(
        tmp_path,
        timeouts={"discovery_s": 1.0},
        zenoh={"listen": [f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"]},
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "companion",
            "run",
            "--connection",
            f"udpin:127.0.0.1:{port}",
            "--config",
            str(mission),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1  # a connection failure: one line, exit 2
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["outcome"] == "failed" and "no autopilot HEARTBEAT" in report["reason"]
