"""The energy monitor (predicted vs measured spend, return-home reserve) and the in-flight search session."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion.core.belief import BeliefMap
from companion.mission.core.assets import MissionAssets, start_node_ne_m
from companion.mission.core.energy_monitor import EnergyMonitor, landing_energy_j
from companion.mission.core.search_loop import SearchSession, StaleDecisionError
from companion.mission.core.trajectory import line_energy_j
from tests.companion.mission.mission_helpers import FirstValid, small_assets


@pytest.fixture
def assets(tmp_path: Path) -> MissionAssets:
    return small_assets(tmp_path)


def _monitor(a: MissionAssets) -> EnergyMonitor:
    m = EnergyMonitor(a.config.energy, a.table, a.grid)
    m.start(consumed_j=500.0)
    return m


def test_spend_is_the_larger_of_predicted_and_measured_plus_committed(assets: MissionAssets) -> None:
    m = _monitor(assets)
    m.charge(1000.0, end_s=10.0)
    m.observe_battery(800.0, t_s=1.0)  # 300 J measured since arming, the primitive still flying
    assert m.measured_j == 300.0 and m.committed_j == 1000.0
    assert m.spent_j == pytest.approx(1300.0)  # measured + still committed beats predicted 1000
    m.observe_battery(1300.0, t_s=11.0)  # primitive done: 800 J measured
    assert m.committed_j == 0.0 and m.spent_j == pytest.approx(1000.0)  # the prediction is larger
    m.observe_battery(2000.0, t_s=12.0)
    assert m.spent_j == pytest.approx(1500.0)  # the vehicle drew more than predicted: measured wins
    assert m.left_j == pytest.approx(assets.config.energy.budget_j - 1500.0)
    m.sync()
    assert m.predicted_j == pytest.approx(1500.0)


def test_battery_counter_reset_and_carried_spend(assets: MissionAssets) -> None:
    m = _monitor(assets)
    m.observe_battery(1500.0, 1.0)
    m.observe_battery(100.0, 2.0)  # the autopilot restarted its count: nothing is forgotten
    assert m.measured_j == pytest.approx(1000.0)
    m.observe_battery(400.0, 3.0)
    assert m.measured_j == pytest.approx(1300.0)
    m.start(consumed_j=0.0, carried_j=5000.0)  # a resumed mission
    assert m.spent_j == 5000.0
    m.observe_battery(float("nan"), 4.0)
    assert m.spent_j == 5000.0


def test_return_energy_from_hover_is_the_straight_line(assets: MissionAssets) -> None:
    m = _monitor(assets)
    e = assets.config.energy
    energy, edge = m.return_from([0], [[12.0, 16.0]])
    line = float(line_energy_j(20.0, e.return_speed_m_s, e.return_accel_m_s2, m.power))
    v, w = e.return_speed_m_s, e.wind_margin_m_s
    headwind = m.power.drag_w_per_m3_s3 * ((v + w) ** 3 - v**3) * (20.0 / v + v / e.return_accel_m_s2)
    expected = e.return_margin * (line + headwind) + m.landing_j
    assert edge[0] == -1 and energy[0] == pytest.approx(expected)


def test_the_return_prices_the_landing_from_the_flight_altitude(assets: MissionAssets) -> None:
    e = assets.config.energy
    power = EnergyMonitor(e, assets.table, assets.grid).power
    # 30 m: 25 m at the fast descent speed, 5 m at the slow one, and the hover, drag with the headwind
    legs = ((0.0, e.land_hover_s), (e.land_fast_speed_m_s, 25.0 / e.land_fast_speed_m_s),
            (e.land_speed_m_s, 5.0 / e.land_speed_m_s))
    drag = power.drag_w_per_m3_s3
    want = sum((power.hover_w + drag * (v * v + e.wind_margin_m_s**2) ** 1.5) * t for v, t in legs)
    assert e.land_slow_alt_m == 5.0 and landing_energy_j(30.0, e, power) == pytest.approx(want)
    high = EnergyMonitor(e, assets.table, assets.grid, altitude_m=30.0)
    low = EnergyMonitor(e, assets.table, assets.grid, altitude_m=10.0)
    assert high.landing_j == pytest.approx(e.return_margin * want) and low.landing_j < high.landing_j
    ret_high, _ = high.return_from([0], [[10.0, 10.0]])
    ret_low, _ = low.return_from([0], [[10.0, 10.0]])
    assert ret_high[0] - ret_low[0] == pytest.approx(high.landing_j - low.landing_j)
    # the reserve is what must be left on the ground: over home the landing must still be covered
    high.start(consumed_j=0.0)
    high.observe_battery(e.budget_j - e.reserve_j - high.landing_j / 2, 1.0)
    assert not high.reserve_ok_at_home() and high.reserve_ok_on_ground()


def test_return_from_a_moving_vertex_brakes_first(assets: MissionAssets) -> None:
    m = _monitor(assets)
    moving = next(
        int(assets.lattice.edge_to[e]) for e in assets.lattice.edges_from(0) if assets.lattice.edge_to[e]
    )
    energy, edge = m.return_from([moving], [[10.0, 10.0]])
    assert edge[0] >= 0 and int(assets.lattice.edge_to[edge[0]]) == 0
    assert energy[0] > assets.table.energy_j[edge[0]]  # the brake plus the line home


def test_extra_energy_is_return_plus_reserve(assets: MissionAssets) -> None:
    m = _monitor(assets)
    extra = m.extra_energy_j(0, [10.0, 10.0])
    edges = assets.table.action_table[0]
    assert np.all(np.isinf(extra[edges < 0]))
    assert np.all(extra[edges >= 0] >= assets.config.energy.reserve_j)
    assert m.battery_critical(5.0) and not m.battery_critical(50.0) and not m.battery_critical(None)


def _session(a: MissionAssets) -> SearchSession:
    s = SearchSession(a, BeliefMap(a.grid, a.prior, 0.95, a.obstacles), _monitor(a))
    s.set_node(0, start_node_ne_m(a, (0.0, 0.0)))
    return s


def test_commit_charges_energy_and_moves_the_node(assets: MissionAssets) -> None:
    s = _session(assets)
    ctx = s.context()
    assert ctx is not None and ctx.valid.any() and ctx.altitude_m == 10.0
    action = FirstValid().choose(ctx)
    d = s.commit(ctx, action, start_s=50.0)
    edge = int(assets.table.action_table[0, action])
    assert d.edge_id == edge and d.number == 0 and s.decisions == 1
    assert s.monitor.predicted_j == pytest.approx(assets.table.energy_j[edge])
    assert s.vertex == int(assets.lattice.edge_to[edge])
    assert np.allclose(s.node_ne_m, d.start_ne_m + assets.table.displacement_m[edge])
    assert d.margin_j >= 0
    # the context's reserve is what a search ending at its node must keep: the return + the reserve
    ret, _ = s.monitor.return_from([ctx.vertex], ctx.position_ne_m)
    want = float(ret[0]) + assets.config.energy.reserve_j
    assert ctx.reserve_j > 0 and ctx.reserve_j == pytest.approx(want)
    ctx2 = s.context()
    assert ctx2 is not None and ctx2.reserve_j == pytest.approx(s.reserve_here_j())
    # the same context again is stale: the node moved
    with pytest.raises(StaleDecisionError, match="vertex"):
        s.commit(ctx, action, start_s=60.0)
    assert s.decisions == 1


def test_invalid_planner_answers_are_refused(assets: MissionAssets) -> None:
    s = _session(assets)
    ctx = s.context()
    assert ctx is not None
    bad = int(np.flatnonzero(~ctx.valid)[0])
    with pytest.raises(ValueError, match="not a valid action"):
        s.commit(ctx, bad, 0.0)
    assert s.decisions == 0 and s.monitor.predicted_j == 0.0


def test_budget_exhaustion_ends_the_search_on_energy(assets: MissionAssets) -> None:
    s = _session(assets)
    s.monitor.charge(assets.config.energy.budget_j - assets.config.energy.reserve_j, end_s=math.inf)
    assert s.context() is None and s.energy_limited()
    ctx_moves = s.brake_edge()
    assert ctx_moves == -1  # at hover: nothing to brake


def test_a_decision_is_rechecked_against_the_budget_at_commit(assets: MissionAssets) -> None:
    s = _session(assets)
    ctx = s.context()
    assert ctx is not None
    s.monitor.observe_battery(500.0 + assets.config.energy.budget_j, 1.0)  # the battery says: all spent
    with pytest.raises(StaleDecisionError, match="budget"):
        s.commit(ctx, FirstValid().choose(ctx), 0.0)


def test_brake_fallback_edge(assets: MissionAssets) -> None:
    s = _session(assets)
    ctx = s.context()
    assert ctx is not None
    moving = [
        a for a in np.flatnonzero(ctx.valid) if int(assets.lattice.edge_to[assets.table.action_table[0, a]])
    ]
    s.commit(ctx, int(moving[0]), 0.0)
    brake = s.brake_edge()
    assert brake >= 0 and int(assets.lattice.edge_to[brake]) == 0
    s.commit_edge(brake, 10.0)
    assert s.vertex == 0 and s.decisions == 2
    with pytest.raises(ValueError, match="does not leave"):
        s.commit_edge(brake, 20.0)
