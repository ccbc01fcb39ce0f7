"""Metrics: the paper's Table 1 definitions, found-vs-budget curves, KL summaries."""

from __future__ import annotations

import numpy as np
import pytest

from companion.core.belief import BeliefMap, entropy_bits
from companion.core.frames import GridSpec
from companion.core.metrics import (
    coverage_pct,
    entropy_reduction_pct,
    episode_metrics,
    false_alarms,
    found_curve_area,
    found_vs_budget,
    kl_summary,
    search_efficiency_pct,
    targets_found,
)
from companion.core.sensor import SensorModel


def test_coverage_counts_cells_whose_belief_moved() -> None:
    b0 = np.full((4, 5), 0.3)
    b1 = b0.copy()
    b1[0, 0] += 0.5
    b1[1, 1] -= 0.002
    b1[2, 2] += 0.0005  # below the 1e-3 tolerance
    assert coverage_pct(b0, b1) == pytest.approx(100 * 2 / 20)
    batch = coverage_pct(np.stack([b0, b0]), np.stack([b0, b1]))
    np.testing.assert_allclose(batch, [0.0, 10.0])
    with pytest.raises(ValueError, match="same shape"):
        coverage_pct(b0, b1[:3])
    with pytest.raises(ValueError, match="NaN"):
        coverage_pct(b0, np.full((4, 5), np.nan))


def test_entropy_reduction_and_search_efficiency() -> None:
    assert entropy_reduction_pct(200.0, 50.0) == pytest.approx(75.0)
    np.testing.assert_allclose(entropy_reduction_pct([100.0, 10.0], [100.0, 0.0]), [0.0, 100.0])
    assert search_efficiency_pct(9, 12) == pytest.approx(75.0)
    with pytest.raises(ValueError, match="h_init"):
        entropy_reduction_pct(0.0, 0.0)
    with pytest.raises(ValueError, match="h_final"):
        entropy_reduction_pct(1.0, float("nan"))
    with pytest.raises(ValueError, match="present"):
        search_efficiency_pct(0, 0)
    with pytest.raises(ValueError, match="found"):
        search_efficiency_pct(5, 4)


def test_found_and_false_alarms_and_episode_metrics() -> None:
    grid = GridSpec((10, 10))
    targets = np.zeros(grid.shape, dtype=bool)
    targets[[2, 7], [2, 7]] = True
    b = BeliefMap(grid, np.full(grid.shape, 0.2))
    sensor = SensorModel()
    obs = sensor.observe(grid, (2, 2))
    for _ in range(3):
        b.update(obs.cells, targets[obs.cells[:, 0], obs.cells[:, 1]].astype(np.uint8), obs.error_rate)
    prob = b.prob
    assert targets_found(prob, targets) == 1 and false_alarms(prob, targets) == 0
    m = episode_metrics(b.prior_prob, prob, targets)
    assert m.found == 1 and m.present == 2 and m.search_efficiency_pct == pytest.approx(50.0)
    assert m.coverage_pct == pytest.approx(25.0)
    expected = 100 * (1 - entropy_bits(prob) / entropy_bits(b.prior_prob))
    assert m.entropy_reduction_pct == pytest.approx(expected)
    with pytest.raises(ValueError, match="bool"):
        targets_found(prob, targets.astype(int))


def test_found_vs_budget_is_a_step_function() -> None:
    spent = [10.0, 20.0, 20.0, 35.0]
    found = [0, 1, 2, 4]
    curve = found_vs_budget(spent, found, [0.0, 10.0, 19.9, 20.0, 34.0, 100.0])
    np.testing.assert_array_equal(curve, [0, 0, 0, 2, 2, 4])
    assert found_vs_budget([], [], [1.0, 2.0]).tolist() == [0.0, 0.0]
    grid = np.linspace(0, 40, 5)
    area = found_curve_area(found_vs_budget(spent, found, grid), grid, present=4)
    assert 0 < area < 1
    assert found_curve_area(np.full(5, 4.0), grid, present=4) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="non-decreasing"):
        found_vs_budget([2.0, 1.0], [0, 1], grid)
    with pytest.raises(ValueError, match="same length"):
        found_vs_budget([1.0], [0, 1], grid)


def test_kl_summary() -> None:
    s = kl_summary([0.2, 0.4, 0.9])
    assert s.n == 3 and s.mean == pytest.approx(0.5) and s.min == 0.2 and s.max == 0.9
    with pytest.raises(ValueError, match="at least one"):
        kl_summary([])
