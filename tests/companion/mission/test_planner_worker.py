"""The planner process rebuilds every field of the planning context it is sent."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from companion.core.belief import BeliefMap
from companion.mission.config.mission_config import load_mission
from companion.mission.core.assets import load_assets, start_node_ne_m
from companion.mission.core.energy_monitor import EnergyMonitor
from companion.mission.core.search_loop import SearchSession
from companion.mission.runtime.planner_worker import _DYNAMIC, _STATIC, PlannerWorker
from companion.planners.base import PlanningContext
from tests.companion.mission.mission_helpers import write_mission


def test_dynamic_and_static_parts_are_the_whole_context() -> None:
    names = {f.name for f in dataclasses.fields(PlanningContext)}
    assert set(_DYNAMIC) | set(_STATIC) == names and not set(_DYNAMIC) & set(_STATIC)


def test_the_worker_gets_the_contexts_reserve(tmp_path: Path) -> None:
    echo = {"name": "tests.companion.mission.mission_helpers:echo_reserve", "params": {}}
    config = load_mission(write_mission(tmp_path, planner=echo))
    a = load_assets(config)
    monitor = EnergyMonitor(a.config.energy, a.table, a.grid)
    monitor.start(consumed_j=500.0)
    session = SearchSession(a, BeliefMap(a.grid, a.prior, 0.95, a.obstacles), monitor)
    session.set_node(0, start_node_ne_m(a, (0.0, 0.0)))
    ctx = session.context()
    assert ctx is not None and ctx.reserve_j > a.config.energy.reserve_j
    worker = PlannerWorker(config)
    try:
        worker.start()
        assert worker.choose(ctx) == round(ctx.reserve_j)
    finally:
        worker.close()


_ORPHAN = """
import multiprocessing, sys
from companion.mission.config.mission_config import load_mission
from companion.mission.runtime.planner_worker import _worker_main

if __name__ == "__main__":
    parent, child = multiprocessing.get_context("spawn").Pipe()
    proc = multiprocessing.get_context("spawn").Process(
        target=_worker_main, args=(child, load_mission(sys.argv[1])), name="planner")
    proc.start()
    child.close()
    parent.close()  # the daemon gave up (e.g. the link failed) before the planner was ready
    proc.join(60)
    print(proc.exitcode)
"""


def test_a_worker_whose_daemon_is_gone_ends_quietly(tmp_path: Path) -> None:
    """The planner gets ready after the daemon closed its end: no BrokenPipeError traceback."""
    import subprocess
    import sys

    mission = write_mission(tmp_path)
    script = tmp_path / "orphan.py"
    script.write_text(_ORPHAN)
    proc = subprocess.run([sys.executable, str(script), str(mission)], capture_output=True, text=True,
                          timeout=120, cwd=Path(__file__).resolve().parents[3])
    assert proc.stdout.strip() == "0", proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
