"""The reward: each term against its definition, on hand-made and on simulated steps."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from companion.core.belief import entropy_bits
from companion.core.search import EdgeTable, sample_cells
from companion.core.sensor import SensorConfig, SensorModel
from companion.core.simulate import SearchBatch, StepResult
from companion.worlds import WorldConfig, generate_world
from policies.reward import RewardConfig, compute_reward


def step_result(**over: Any) -> StepResult:
    base: dict[str, Any] = dict(
        edge_id=np.array([3, 7]), energy_j=np.array([800.0, 1200.0]), cost=np.array([4000.0, 9000.0]),
        entropy_before_bits=np.array([700.0, 650.0]), entropy_after_bits=np.array([691.0, 650.0]),
        footprint_prior_mass=np.array([12.0, 0.0]), newly_found=np.array([0, 2]), n_frames=np.array([9, 0]),
        done=np.array([False, True]))
    base.update(over)
    return StepResult(**base)


def test_terms_follow_the_paper_formula() -> None:
    terms = compute_reward(RewardConfig(), step_result(), n_cells=900, initial_mass=np.array([400.0, 300.0]),
                           n_targets=np.array([10, 20]))
    np.testing.assert_allclose(terms.entropy, [10 * 9 / 900, 0.0])
    np.testing.assert_allclose(terms.coverage, [15 * 12 / 400, 0.0])
    np.testing.assert_allclose(terms.cost, [-0.4, -0.9])
    np.testing.assert_allclose(terms.target, [0.0, 100 / 20 * 2])
    np.testing.assert_allclose(terms.total, terms.entropy + terms.coverage + terms.cost + terms.target)
    np.testing.assert_array_equal(terms.invalid, [0.0, 0.0])


def test_coefficients_come_from_the_config() -> None:
    cfg = RewardConfig(entropy_weight=1.0, coverage_weight=2.0, cost_weight=0.0, energy_weight_per_j=1e-3,
                       target_bonus_total=35.0, invalid_action_penalty=1.0)
    terms = compute_reward(cfg, step_result(), 900, np.array([400.0, 300.0]), np.array([10, 20]),
                           invalid=np.array([False, True]))
    np.testing.assert_allclose(terms.entropy, [9 / 900, 0.0])
    np.testing.assert_allclose(terms.coverage, [2 * 12 / 400, 0.0])
    np.testing.assert_allclose(terms.cost, [-0.8, -1.2])
    np.testing.assert_allclose(terms.target, [0.0, 3.5])
    np.testing.assert_allclose(terms.invalid, [0.0, -1.0])


def test_a_simulated_step_is_rewarded_from_the_belief_it_changed(table: EdgeTable) -> None:
    world = generate_world(11)
    sb = SearchBatch([world], table, SensorModel(), [np.random.default_rng(0)])
    action = int(np.flatnonzero(sb.valid_mask()[0])[5])
    before = sb.prob[0].copy()
    edge = table.action_table[0, action]
    centres, _ = sample_cells(table, world.grid, np.array([edge]), sb.position_ne_m)
    res = sb.step([action])
    terms = compute_reward(RewardConfig(), res, world.grid.n_cells, sb.prior_mass, sb.n_targets)
    dh = float(entropy_bits(before)) - float(entropy_bits(sb.prob[0]))
    assert terms.entropy[0] == pytest.approx(10 * dh / 900, rel=1e-9)
    seen = np.zeros(900, dtype=bool)  # the 5 x 5 footprints around every frame centre, each cell once
    for c in centres[0][centres[0] >= 0]:
        i, j = divmod(int(c), 30)
        seen.reshape(30, 30)[max(i - 2, 0):i + 3, max(j - 2, 0):j + 3] = True
    assert terms.coverage[0] == pytest.approx(15 * before.ravel()[seen].sum() / world.prior.sum(), rel=1e-9)
    assert terms.cost[0] == pytest.approx(-table.lattice.cost[edge] / 1e4)


def test_coverage_can_leave_out_cells_already_found() -> None:
    res = step_result(footprint_open_mass=np.array([5.0, 0.0]))
    mass, targets = np.array([400.0, 300.0]), np.array([10, 20])
    paper = compute_reward(RewardConfig(), res, 900, mass, targets)
    np.testing.assert_allclose(paper.coverage, [15 * 12 / 400, 0.0])
    open_only = compute_reward(RewardConfig(coverage_counts_found=False), res, 900, mass, targets)
    np.testing.assert_allclose(open_only.coverage, [15 * 5 / 400, 0.0])
    np.testing.assert_allclose(open_only.total - paper.total, open_only.coverage - paper.coverage)
    with pytest.raises(ValueError, match="footprint_open_mass"):
        compute_reward(RewardConfig(coverage_counts_found=False), step_result(), 900, mass, targets)
    with pytest.raises(ValueError, match="coverage_counts_found: must be true or false, got 'no'"):
        RewardConfig.from_dict({"coverage_counts_found": "no"})


def test_a_simulated_step_counts_open_mass_below_the_found_threshold(table: EdgeTable) -> None:
    world = generate_world(11)
    sb = SearchBatch([world], table, SensorModel(), [np.random.default_rng(0)])
    action = int(np.flatnonzero(sb.valid_mask()[0])[5])
    edge = table.action_table[0, action]
    centres, _ = sample_cells(table, world.grid, np.array([edge]), sb.position_ne_m)
    seen = np.zeros((30, 30), dtype=bool)
    for c in centres[0][centres[0] >= 0]:
        i, j = divmod(int(c), 30)
        seen[max(i - 2, 0):i + 3, max(j - 2, 0):j + 3] = True
    rows, cols = np.nonzero(seen)
    sb.log_odds[0, rows[:4], cols[:4]] = 5.0  # four seen cells already past 0.95 (logit 2.94)
    sb.log_odds[0, rows[4], cols[4]] = 2.9  # one just below it
    before = sb.prob[0].copy()
    res = sb.step([action])
    assert res.footprint_prior_mass[0] == pytest.approx(before[seen].sum(), rel=1e-12)
    open_cells = seen & (before < 0.95)
    assert open_cells.sum() == seen.sum() - 4
    assert res.footprint_open_mass[0] == pytest.approx(before[open_cells].sum(), rel=1e-12)
    terms = compute_reward(RewardConfig(coverage_counts_found=False), res, 900, sb.prior_mass, sb.n_targets)
    assert terms.coverage[0] == pytest.approx(15 * before[open_cells].sum() / world.prior.sum(), rel=1e-9)


def test_the_target_bonus_adds_up_to_100_for_all_targets(table: EdgeTable) -> None:
    perfect = SensorModel(SensorConfig(centre_error=0.001, error_per_m_from_centre=0.0, min_error_rate=0.001))
    world = generate_world(5, WorldConfig(targets_min=12, targets_max=12))
    sb = SearchBatch([world], table, perfect, [np.random.default_rng(1)])
    pick = np.random.default_rng(2)
    bonus = 0.0
    while sb.valid_mask().any():
        res = sb.step([pick.choice(np.flatnonzero(sb.valid_mask()[0]))])
        bonus += float(compute_reward(RewardConfig(), res, 900, sb.prior_mass, sb.n_targets).target[0])
    found = int(sb.n_found()[0])
    assert found > 0 and bonus == pytest.approx(100.0 * found / 12)


@pytest.mark.parametrize(("field", "value"), [("cost_weight", -1.0), ("energy_weight_per_j", -0.1),
                                              ("invalid_action_penalty", -1.0), ("entropy_weight", math.nan),
                                              ("target_bonus_total", math.inf)])
def test_config_rejects_bad_values(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        RewardConfig(**{field: value})


def test_config_from_dict() -> None:
    assert RewardConfig.from_dict({"target_bonus_total": 35}).target_bonus_total == 35.0
    with pytest.raises(ValueError, match=r"unknown key 'bonus' \(known: entropy_weight"):
        RewardConfig.from_dict({"bonus": 1.0})
    with pytest.raises(ValueError, match="cost_weight: must be a number, got 'small'"):
        RewardConfig.from_dict({"cost_weight": "small"})
    assert RewardConfig.from_dict(RewardConfig().to_dict()) == RewardConfig()


def test_bad_inputs_are_named() -> None:
    res = step_result()
    with pytest.raises(ValueError, match="initial_mass"):
        compute_reward(RewardConfig(), res, 900, np.array([0.0, 1.0]), np.array([1, 1]))
    with pytest.raises(ValueError, match="initial_mass"):
        compute_reward(RewardConfig(), res, 900, np.array([1.0]), np.array([1, 1]))
    with pytest.raises(ValueError, match="n_targets"):
        compute_reward(RewardConfig(), res, 900, np.array([1.0, 1.0]), np.array([1, 0]))
    with pytest.raises(ValueError, match="n_cells"):
        compute_reward(RewardConfig(), res, 0, np.array([1.0, 1.0]), np.array([1, 1]))
