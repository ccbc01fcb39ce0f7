"""Recovery, end to end on an ArduPilot-flavoured SITL: a radio dropout mid-search, then a daemon crash.

1. The link goes silent (a UDP relay drops everything) longer than the heartbeat timeout: the
   daemon must stop planning and streaming (the autopilot's offboard-loss failsafe takes over),
   and when the heartbeats come back re-assess and resume the search.
2. The daemon is then killed (SIGKILL: no shutdown at all) and started again with ``--resume``:
   it must find the vehicle flying and keep what the checkpoint holds (belief, decisions, spend).
3. The operator stops the resumed mission (SIGTERM): the search ends, the vehicle returns home,
   lands and disarms.
"""

from __future__ import annotations

import json
import shutil
import signal
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion.mission.core.checkpoint import load_checkpoint
from companion.mission.outputs.mission_log import read_log
from tests.companion.mission.sitl_fixtures import DAEMON_WALL_TIMEOUT_S, MissionRig, StatusWatcher

pytestmark = [pytest.mark.integration, pytest.mark.slow]
HEARTBEAT_TIMEOUT_S = 1.0
DROPOUT_WALL_S = 2.5


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[MissionRig]:
    mission = {
        "timeouts": {"heartbeat_s": HEARTBEAT_TIMEOUT_S, "link_lost_give_up_s": 60.0},
        "checkpoint_interval_s": 2.0,
    }
    # The vehicle hovers on the clock (4x) while the killed daemon restarts: ~10 s of wall time on
    # a busy 2-core machine is ~9 kJ (and more under load), so the budget leaves the resumed search
    # that much and more, on top of the ~5 kJ the return prices for the landing from 10 m and the
    # headwind allowance.
    with MissionRig(
        tmp_path, relay=True, budget_j=50_000.0, mission=mission, sitl={"autopilot": "ardupilot"}
    ) as r:
        yield r


def test_link_dropout_then_crash_resume_and_operator_stop(rig: MissionRig) -> None:
    assert rig.relay is not None
    watcher = StatusWatcher(rig.zenoh_port)
    try:
        rig.start_daemon()
        watcher.wait_for(lambda s: s.state == "searching" and s.decisions >= 2, 120, "searching")
        rig.relay.blocked.set()  # the radio drops out
        watcher_states_before = len(watcher.states)
        time.sleep(DROPOUT_WALL_S)
        rig.relay.blocked.clear()
        watcher.wait_for(lambda s: s.state == "searching" and s.link == "up", 120, "searching again")
        assert rig.relay.dropped > 0 and len(watcher.states) > watcher_states_before
        resumed_at = watcher.latest.decisions if watcher.latest else 0
        watcher.wait_for(lambda s: s.decisions >= resumed_at + 2, 120, "two more decisions")
        time.sleep(1.0)  # a periodic checkpoint after the resumed decisions (every 2 s of vehicle time)
        assert rig.proc is not None
        rig.proc.send_signal(signal.SIGKILL)  # the daemon crashes: nothing is flushed, no report
        rig.proc.wait(30)
        shutil.copy(rig.log_dir / "checkpoint.npz", rig.folder / "at_crash.npz")
        assert not (rig.log_dir / "report.json").exists()
        crashed_at = load_checkpoint(rig.folder / "at_crash.npz").decisions
        watcher.latest = None  # forget the crashed daemon's last status
        proc = rig.start_daemon("--resume")
        watcher.wait_for(lambda s: s.state == "searching" and s.decisions > crashed_at, 120, "resumed search")
        proc.send_signal(signal.SIGTERM)  # the operator ends the mission: return home and land
        stdout, _ = proc.communicate(timeout=DAEMON_WALL_TIMEOUT_S)
    finally:
        watcher.close()
    assert proc.returncode == 0, stdout[-3000:]
    _assert_link_loss_handled(rig)
    _assert_resumed_without_loss(rig)


def _assert_link_loss_handled(rig: MissionRig) -> None:
    events = read_log(rig.log_dir / "mission.jsonl")
    targets = [e["to"] for e in events if e["event"] == "transition"]
    i = targets.index("link_lost")
    assert targets[i - 1] == "searching"
    assert targets[i + 1 : i + 4] == ["starting_offboard", "transit", "searching"]
    links = [e["link_event"] for e in events if e["event"] == "link"]
    assert links[:3] == ["connected", "lost", "reconnected"]
    reassess = next(e for e in events if e["event"] == "reassess")
    assert reassess["verdict"] == "resume" and reassess["in_air"] is True
    # while the link was down nothing was streamed: the vehicle's own failsafe flew it
    lost_t = next(e["t_vehicle_s"] for e in events if e.get("link_event") == "lost")
    back_t = next(e["t_vehicle_s"] for e in events if e.get("link_event") == "reconnected")
    arrivals = np.asarray(rig.setpoint_arrivals_s)
    assert not np.any((arrivals > lost_t + 0.5) & (arrivals < back_t))


def _assert_resumed_without_loss(rig: MissionRig) -> None:
    report = json.loads((rig.log_dir / "report.json").read_text())
    assert report["mission"]["resumed"] is True and report["mission"]["autopilot"] == "ardupilot"
    assert report["outcome"] == "aborted_by_operator" and "SIGINT/SIGTERM" in report["reason"]
    assert [t["to"] for t in report["transitions"]][:3] == ["preflight", "starting_offboard", "transit"]
    assert "already flying" in report["transitions"][1]["reason"]
    status = rig.server.status()
    assert not status.armed and status.landed_state == 1
    crash = load_checkpoint(rig.folder / "at_crash.npz")
    final = load_checkpoint(rig.log_dir / "checkpoint.npz")
    assert np.all(final.belief.coverage >= crash.belief.coverage)  # every reading before the crash kept
    assert final.belief.coverage.sum() > crash.belief.coverage.sum()
    assert report["decisions"] > crash.decisions >= 4
    assert report["energy"]["spent_j"] > crash.spent_j
    assert report["energy"]["reserve_held"] is True


def test_battery_critical_aborts_to_land(tmp_path: Path) -> None:
    from sitl_stub.battery import BatteryConfig
    from sitl_stub.config import VehicleModels

    # the pack starts above the mission's critical 10 % (the autopilot's own thresholds below it),
    # by enough that the disarmed drain (5 W: 0.1 % of the 75 Wh pack per 54 s of vehicle time)
    # before a slow daemon start on a loaded machine cannot take the reported integer percent
    # down to 10 before preflight; in the air it crosses 10 % within a few primitives
    models = VehicleModels(
        battery=BatteryConfig(start_pct=11.4, low_pct=5.0, critical_pct=3.0, emergency_pct=2.0)
    )
    with MissionRig(tmp_path, budget_j=60_000.0, sitl={"models": models}) as rig:
        out = rig.run_daemon()
        assert out.returncode == 1, out.stdout[-3000:]  # not a normal landing at home
        report = json.loads((rig.log_dir / "report.json").read_text())
        assert report["outcome"] == "aborted_battery_critical"
        targets = [t["to"] for t in report["transitions"]]
        assert targets[-3:] == ["landing", "disarming", "done"] and "returning" not in targets
        assert report["vehicle"]["battery_pct"] <= 10.0
        status = rig.server.status()
        assert not status.armed and status.landed_state == 1
        events = read_log(rig.log_dir / "mission.jsonl")
        assert any(e["event"] == "battery" and e["critical"] for e in events)


def _freeze_through_the_failsafe(tmp_path: Path,
                                 before_freeze: Callable[[Any, StatusWatcher, MissionRig], None],
                                 budget_j: float = 16_000.0
                                 ) -> tuple[MissionRig, dict[str, Any], list[str], int]:
    """Fly a PX4 mission, call before_freeze(daemon, watcher, rig) once it searches, then freeze the
    daemon (SIGSTOP) long enough for the offboard-loss failsafe to hold the vehicle but not for a
    link loss; returns the rig, the report, its transition targets and the offboard loss's index."""
    with MissionRig(tmp_path, budget_j=budget_j) as rig:
        watcher = StatusWatcher(rig.zenoh_port)
        try:
            proc = rig.start_daemon()
            watcher.wait_for(lambda s: s.state == "searching" and s.decisions >= 2, 120, "searching")
            before_freeze(proc, watcher, rig)
            proc.send_signal(signal.SIGSTOP)
            time.sleep(0.8)  # 3.2 s of vehicle time at 4x: beyond the 1 s failsafe, within the 3 s heartbeat
            proc.send_signal(signal.SIGCONT)
            stdout, _ = proc.communicate(timeout=DAEMON_WALL_TIMEOUT_S)
        finally:
            watcher.close()
        assert proc.returncode == 0, stdout[-3000:]
        report = json.loads((rig.log_dir / "report.json").read_text())
        targets = [t["to"] for t in report["transitions"]]
        assert "offboard_lost" in targets, ([(x["t_vehicle_s"], x["to"]) for x in report["transitions"]],
                                            stdout[-3000:])
        return rig, report, targets, targets.index("offboard_lost")


def test_a_stalled_daemon_takes_the_vehicle_back_from_the_failsafe(tmp_path: Path) -> None:
    """The daemon process is frozen (SIGSTOP) long enough for PX4's offboard-loss failsafe to hold the
    vehicle, but not for a link loss: once thawed it must notice, take control back and finish."""
    _, report, targets, i = _freeze_through_the_failsafe(tmp_path, lambda proc, watcher, rig: None)
    assert targets[i - 1] == "searching" and targets[i + 1 : i + 4] == [
        "starting_offboard",
        "transit",
        "searching",
    ]
    assert "retaking control from AUTO.LOITER" in report["transitions"][i + 1]["reason"]
    assert (
        report["outcome"] in ("returned_on_reserve", "completed") and report["vehicle"]["landed"] is True
    )
    assert "link_lost" not in targets


RETURN_FROM_M = 10.0  # the search area is 30 m x 30 m, home 5 m in from a corner


def test_a_failsafe_during_the_return_is_taken_back_and_the_vehicle_still_flies_home(tmp_path: Path) -> None:
    """The operator ends the search; while the vehicle flies home the daemon freezes long enough for
    PX4's offboard-loss failsafe to hold it. Taken back, the stream holds where the vehicle was,
    open-ended, and the line home must start from there (it used to fail: "cannot schedule after a
    segment that never ends", leaving the vehicle loitering in the air)."""

    def stop_then_wait_for_the_return(proc: Any, watcher: StatusWatcher, rig: MissionRig) -> None:
        # far enough out that the line home (4 m/s) outlasts the sender's queued frames plus PX4's 1 s
        # offboard-loss timeout: from closer in, a late freeze could find the vehicle home already
        while float(np.hypot(*rig.server.status().vehicle.pos_ned_m[:2])) < RETURN_FROM_M:
            assert proc.poll() is None, f"the mission ended before it went {RETURN_FROM_M} m from home"
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)
        watcher.wait_for(lambda s: s.state == "returning", 60, "returning")

    rig, report, targets, i = _freeze_through_the_failsafe(tmp_path, stop_then_wait_for_the_return,
                                                         budget_j=24_000.0)  # time to go that far
    assert targets[i - 1] == "returning" and targets[i + 1 : i + 3] == ["starting_offboard", "returning"]
    assert report["transitions"][i + 1]["reason"].endswith(": return")
    assert report["outcome"] == "aborted_by_operator", report["reason"]
    assert report["vehicle"]["landed"] is True
    status = rig.server.status()
    assert not status.armed and status.landed_state == 1
