"""A planner that misses every deadline ends the search instead of hovering the battery away."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from companion.mission.flight.phases.search import MAX_CONSECUTIVE_LATE
from tests.companion.mission.sitl_fixtures import MissionRig


@pytest.mark.integration
@pytest.mark.slow
def test_a_planner_that_never_keeps_up_sends_the_vehicle_home(tmp_path: Path) -> None:
    mission = {"planner": {"name": "tests.companion.mission.mission_helpers:too_slow", "params": {}}}
    with MissionRig(tmp_path, mission=mission) as rig:
        proc = rig.run_daemon()
        report = json.loads((rig.log_dir / "report.json").read_text())
        status = rig.server.status()
    assert report["outcome"] == "failed", proc.stdout[-2000:]
    assert "deadlines in a row" in report["reason"]
    # it gave up at the guard, not when the battery ran down to the reserve much later
    assert report["planner"]["late"] == MAX_CONSECUTIVE_LATE and report["decisions"] == 0
    assert report["vehicle"]["landed"] is True and not status.armed
    assert report["energy"]["reserve_held"] is True
