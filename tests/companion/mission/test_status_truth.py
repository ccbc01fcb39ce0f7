"""The live status tells the truth: a real daemon flies a mission against the SITL stub while a Zenoh peer
records every status message; the stream's spend never goes down, and its last message is final, holds
the outcome and carries the report's figures (confirmed targets, energy, reserve margin, decisions)."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from companion.mission.outputs.status import MissionStatus, decode_status
from companion.net.zenoh_session import open_session
from tests.companion.mission.sitl_fixtures import MissionRig

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_last_status_agrees_with_the_report(tmp_path: Path) -> None:
    stream: list[MissionStatus] = []
    with MissionRig(tmp_path) as rig:
        session = open_session(connect=[f"tcp/127.0.0.1:{rig.zenoh_port}"])
        try:
            def on(sample: Any) -> None:
                stream.append(decode_status(sample.payload.to_bytes()))

            sub = session.declare_subscriber("uav/uav1/mission/status", on)
            result = rig.run_daemon()
            sub.undeclare()
        finally:
            session.close()
    assert result.returncode == 0, result.stdout[-3000:]
    report = json.loads((rig.log_dir / "report.json").read_text())
    assert len(stream) > 10
    spent = [s.energy_spent_j for s in stream]
    assert all(b >= a for a, b in itertools.pairwise(spent)), "energy spent went down in the stream"
    assert [s.final for s in stream].count(True) == 1 and stream[-1].final
    last = stream[-1]
    assert last.outcome == report["outcome"] is not None and last.reason == report["reason"]
    assert last.decisions == report["decisions"]
    assert last.targets_found == report["search"]["targets_found"]
    assert last.found_ever == report["search"]["found_ever"] >= last.targets_found
    energy = report["energy"]
    assert last.energy_spent_j == energy["spent_j"] and last.energy_left_j == energy["left_j"]
    assert last.reserve_margin_j == energy["reserve_margin_j"] == energy["left_j"] - energy["reserve_j"]
    assert last.detections["fused"] == report["detections"]["fused"]
    assert all(s.targets_found <= s.found_ever for s in stream)
    # companion run's progress lines (every 5 vehicle s by default): state, targets, energy left, margin
    progress = [line for line in result.stdout.splitlines() if line.startswith("[t=")]
    assert len(progress) >= 2 and all("J left, reserve margin" in line for line in progress), result.stdout

    # the tlog is stamped in vehicle time: its span is the vehicle's (4x SITL), not the wall's
    from pymavlink import mavutil

    tlog = mavutil.mavlink_connection(str(rig.log_dir / "flight.tlog"))
    pairs = []
    while (m := tlog.recv_match(type="LOCAL_POSITION_NED")) is not None:
        pairs.append((m._timestamp, m.time_boot_ms * 1e-3))
    tlog.close()
    span_tlog_s, span_vehicle_s = pairs[-1][0] - pairs[0][0], pairs[-1][1] - pairs[0][1]
    assert span_vehicle_s > 20 and 0.9 < span_tlog_s / span_vehicle_s < 1.1, (span_tlog_s, span_vehicle_s)

    # companion replay rebuilds the same belief from detections.rec and redraws it (the report untouched)
    before = (rig.log_dir / "report.png").read_bytes()
    replayed = subprocess.run([sys.executable, "-m", "companion", "replay", str(rig.log_dir)],
                              capture_output=True, text=True, timeout=120)
    assert replayed.returncode == 0, replayed.stderr
    assert "belief equals the final checkpoint's: True" in replayed.stdout, replayed.stdout
    again = json.loads((rig.log_dir / "replay.json").read_text())
    assert again["frames_fused"] == report["detections"]["fused_mission"] and again["frames_skipped"] == 0
    for key in ("targets_found", "found_ever", "coverage_pct", "cells_seen_pct"):
        assert again["search"][key] == report["search"][key], key
    assert again["path_points"] > 10 and (rig.log_dir / "replay.png").stat().st_size > 0
    assert (rig.log_dir / "report.png").read_bytes() == before
