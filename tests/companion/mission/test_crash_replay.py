"""A crash between two checkpoints loses nothing fused: a real daemon is SIGKILLed mid-search against the SITL
stub, the kill is made to land mid-write of a frame (a torn last record), and ``--resume`` must

* fuse every frame recorded before the kill into the resumed belief (the final belief is exactly the
  prior plus every record in ``detections.rec``: 0 frames lost), with one warning line for the torn
  record;
* continue the decision numbering after the decisions the crashed run took after its checkpoint;
* count the energy the battery drew once: the report's measured spend is the battery's own count
  since the first arming, and the reserve holds at touchdown.
"""

from __future__ import annotations

import itertools
import json
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from companion.core.belief import BeliefMap
from companion.core.detections import decode
from companion.core.sensor import log_odds_delta
from companion.mission.core.checkpoint import load_checkpoint
from companion.mission.core.resume import scan_record_file
from companion.mission.outputs.mission_log import read_log
from tests.companion.mission.sitl_fixtures import DAEMON_WALL_TIMEOUT_S, MissionRig, StatusWatcher

pytestmark = [pytest.mark.integration, pytest.mark.slow]
CHECKPOINT_INTERVAL_S = 16.0  # vehicle s: the kill lands well after one checkpoint and before the next
BATTERY_TOLERANCE_J = 600.0  # BATTERY_STATUS is in hJ at 2 Hz, and the last reading lags touchdown


def _wait_for_file(path: Path, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        if time.monotonic() > deadline:
            raise AssertionError(f"{path} never appeared within {timeout_s} s")
        time.sleep(0.05)


def test_sigkill_mid_search_then_resume_loses_no_fused_frame(tmp_path: Path) -> None:
    mission = {"checkpoint_interval_s": CHECKPOINT_INTERVAL_S}
    # The vehicle hovers while the killed daemon restarts: on a loaded 2-core machine that took up to
    # 40 s of wall time (160 s of vehicle time, ~32 kJ). The budget covers it; the operator then ends the
    # resumed search after two more decisions, so the test does not fly the whole budget.
    with MissionRig(tmp_path, budget_j=80_000.0, mission=mission) as rig:
        watcher = StatusWatcher(rig.zenoh_port)
        try:
            proc = rig.start_daemon()
            watcher.wait_for(lambda s: s.state == "searching" and s.decisions >= 2, 120, "searching")
            _wait_for_file(rig.log_dir / "checkpoint.npz", 120)
            first = load_checkpoint(rig.log_dir / "checkpoint.npz")
            watcher.wait_for(
                lambda s: s.detections["fused"] >= first.record_count + 4
                and s.decisions >= first.decisions + 2,
                120,
                "frames fused and decisions taken after the checkpoint",
            )
            proc.send_signal(signal.SIGKILL)  # no shutdown at all: no final checkpoint, no report
            proc.wait(30)
        finally:
            watcher.close()
        assert not (rig.log_dir / "report.json").exists()
        record = rig.log_dir / "detections.rec"
        at_kill = scan_record_file(record)
        ckpt = load_checkpoint(rig.log_dir / "checkpoint.npz")
        lost_without_replay = len(at_kill.payloads) - ckpt.record_count
        assert at_kill.problem is None and lost_without_replay >= 4
        run1 = read_log(rig.log_dir / "mission.jsonl")
        after_ckpt = [e["number"] for e in run1 if e["event"] == "decision" and e["number"] >= ckpt.decisions]
        assert len(after_ckpt) >= 2
        with open(record, "ab") as fh:  # the kill landed mid-write of one more frame
            fh.write((1000).to_bytes(4, "little") + b"\x00" * 37)

        watcher = StatusWatcher(rig.zenoh_port)
        try:
            proc = rig.start_daemon("--resume")
            after = ckpt.decisions + len(after_ckpt)
            watcher.wait_for(lambda s: s.state == "searching" and s.decisions >= after + 2, 180, "resumed")
            proc.send_signal(signal.SIGTERM)  # the operator ends the search: home and land
            stdout, _ = proc.communicate(timeout=DAEMON_WALL_TIMEOUT_S)
        finally:
            watcher.close()
        assert proc.returncode == 0, stdout[-3000:]
        battery_used_j = rig.server.sim.battery.energy_used_j
    report = json.loads((rig.log_dir / "report.json").read_text())

    # every frame fused before the kill is in the resumed belief, and the record stays readable
    resume = report["resume"]
    assert resume["frames_replayed"] == lost_without_replay and resume["frames_skipped"] == 0
    assert "torn record" in resume["record_repaired"] and resume["checkpoint_frames"] == ckpt.record_count
    warnings = [line for line in stdout.splitlines() if "torn record" in line]
    assert len(warnings) == 1, stdout[-3000:]
    final_record = scan_record_file(record)
    assert final_record.problem is None
    assert final_record.payloads[: len(at_kill.payloads)] == at_kill.payloads
    assert len(final_record.payloads) == report["detections"]["fused_mission"]
    assert report["detections"]["fused_mission"] == len(at_kill.payloads) + report["detections"]["fused"]
    world = rig.world
    rebuilt = BeliefMap(world.grid, world.prior, 0.95, world.no_fly)
    for p in final_record.payloads:
        m = decode(p)
        rebuilt.update_log_odds(m.cells, log_odds_delta(m.z, m.error_rate))
    final = load_checkpoint(rig.log_dir / "checkpoint.npz")
    assert np.array_equal(final.belief.log_odds, rebuilt.log_odds)  # 0 frames lost
    assert np.array_equal(final.belief.coverage, rebuilt.coverage)

    # the decisions after the checkpoint are counted: the numbering continues, no number is reused
    assert resume["checkpoint_decisions"] == ckpt.decisions
    assert resume["decisions_after_checkpoint"] >= len(after_ckpt)
    numbers = [e["number"] for e in read_log(rig.log_dir / "mission.jsonl") if e["event"] == "decision"]
    resumed = numbers[len([e for e in run1 if e["event"] == "decision"]) :]
    assert resumed and resumed[0] == ckpt.decisions + resume["decisions_after_checkpoint"]
    assert all(b > a for a, b in itertools.pairwise(numbers))
    assert report["decisions"] > resumed[-1]

    # energy: the battery's count since the first arming, once (not the checkpoint's plus a second count)
    energy = report["energy"]
    since_arming_j = battery_used_j - ckpt.battery_baseline_j
    assert abs(energy["measured_j"] - since_arming_j) <= BATTERY_TOLERANCE_J, (energy, since_arming_j)
    assert energy["spent_j"] >= since_arming_j - BATTERY_TOLERANCE_J
    assert report["vehicle"]["landed"] is True and energy["reserve_held"] is True
    print(
        f"crash replay: {len(at_kill.payloads)} frames fused before the kill, {lost_without_replay} of them "
        f"after the checkpoint (replayed), 0 lost; {len(final_record.payloads)} recorded in all; "
        f"{resume['decisions_after_checkpoint']} decisions after the checkpoint; measured "
        f"{energy['measured_j']:.0f} J vs the battery's {since_arming_j:.0f} J since arming"
    )
