"""A fence the autopilot cannot take is a preflight failure in one line: the vehicle is never armed, and the
report says why (a real daemon against the SITL stub; the mission's no-fly cells need more fence items than an
autopilot stores)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from companion.worlds import WorldConfig, generate_world, save_world
from tests.companion.mission.mission_helpers import CELL_M
from tests.companion.mission.sitl_fixtures import MissionRig

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_unstorable_fence_fails_the_preflight(tmp_path: Path) -> None:
    checker = tuple((r, c, r + 1, c + 1) for r in range(12) for c in range(12) if (r + c) % 2 == 1)
    cfg = WorldConfig(rows=12, cols=12, cell_m=CELL_M, origin_n_m=-5.0, origin_e_m=-5.0, no_fly_rects=checker)
    save_world(generate_world(9, cfg), tmp_path / "nofly.npz")
    with MissionRig(tmp_path, mission={"prior": {"world": "nofly.npz"}}) as rig:
        result = rig.run_daemon("-q")
        armed_ever = rig.server.sim.autopilot.armed
    assert result.returncode == 1, result.stdout[-2000:]
    report = json.loads((rig.log_dir / "report.json").read_text())
    assert report["outcome"] == "preflight_failed"
    assert report["reason"].startswith("geofence not set on the autopilot, vehicle not armed: ")
    assert "more than the 256" in report["reason"] and "\n" not in report["reason"]
    assert report["vehicle"]["armed"] is False and not armed_ever
    assert not [t for t in report["transitions"] if t["to"] == "arming"]
