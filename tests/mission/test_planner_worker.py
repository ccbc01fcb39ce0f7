"""The planner process rebuilds every field of the planning context it is sent."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from companion.belief import BeliefMap
from companion.mission.assets import load_assets, start_node_ne_m
from companion.mission.config import load_mission
from companion.mission.energy_monitor import EnergyMonitor
from companion.mission.planner_worker import _DYNAMIC, _STATIC, PlannerWorker
from companion.mission.search_loop import SearchSession
from companion.planners.base import PlanningContext
from tests.mission.mission_helpers import write_mission


def test_dynamic_and_static_parts_are_the_whole_context() -> None:
    names = {f.name for f in dataclasses.fields(PlanningContext)}
    assert set(_DYNAMIC) | set(_STATIC) == names and not set(_DYNAMIC) & set(_STATIC)


def test_the_worker_gets_the_contexts_reserve(tmp_path: Path) -> None:
    echo = {"name": "tests.mission.mission_helpers:echo_reserve", "params": {}}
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
