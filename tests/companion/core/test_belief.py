"""Belief map: log-odds updates, entropy, found targets, coverage, validation, checkpoints."""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from companion.core.belief import (
    LOG_ODDS_LIMIT,
    BeliefMap,
    apply_readings,
    cell_entropy_bits,
    entropy_bits,
    entropy_bits_from_log_odds,
    log_odds_from_prob,
    prob_from_log_odds,
)
from companion.core.frames import GridSpec
from companion.core.sensor import SensorModel

GRID = GridSpec((8, 10))
SMALL = settings(max_examples=60, deadline=None)


def _belief(prior: float = 0.3) -> BeliefMap:
    return BeliefMap(GRID, np.full(GRID.shape, prior))


def _state(b: BeliefMap) -> tuple[np.ndarray, np.ndarray]:
    return b.log_odds.copy(), b.coverage.copy()


readings = st.integers(1, 40).flatmap(lambda k: st.tuples(
    hnp.arrays(np.int64, (k,), elements=st.integers(0, GRID.n_cells - 1)),
    hnp.arrays(np.uint8, (k,), elements=st.integers(0, 1)),
    hnp.arrays(np.float64, (k,), elements=st.floats(1e-6, 1 - 1e-6)),
))


@SMALL
@given(st.lists(readings, min_size=1, max_size=25), st.floats(0.01, 0.99))
def test_belief_stays_strictly_inside_0_1(steps: list, prior: float) -> None:
    b = _belief(prior)
    for flat, z, u in steps:
        b.update(np.stack([flat // 10, flat % 10], axis=1), z, u)
        p = b.prob
        assert np.all(p > 0) and np.all(p < 1)
        assert np.all(np.abs(b.log_odds) <= LOG_ODDS_LIMIT)


@SMALL
@given(st.floats(0.01, 0.9), st.floats(0.01, 0.45))
def test_repeated_positive_readings_of_a_target_make_it_found(prior: float, u: float) -> None:
    b = _belief(prior)
    cell = np.array([[3, 4]])
    n_needed = math.ceil((math.log(0.95 / 0.05) - math.log(prior / (1 - prior))) / math.log((1 - u) / u))
    for k in range(n_needed + 1):  # one spare reading for rounding at the exact threshold
        if k < n_needed - 1 or k == 0:
            assert not b.found_mask().any()
        b.update(cell, [1], [u])
    np.testing.assert_array_equal(b.found_cells(), [[3, 4]])


@SMALL
@given(st.floats(0.02, 0.98), st.floats(0.001, 0.49), st.integers(0, GRID.n_cells - 1))
def test_negative_readings_lower_belief(prior: float, u: float, flat: int) -> None:
    b = _belief(prior)
    cell = np.array([[flat // 10, flat % 10]])
    before = b.prob
    b.update(cell, [0], [u])
    after = b.prob
    assert after[cell[0, 0], cell[0, 1]] < before[cell[0, 0], cell[0, 1]]
    mask = np.ones(GRID.shape, bool)
    mask[cell[0, 0], cell[0, 1]] = False
    np.testing.assert_array_equal(after[mask], before[mask])


def test_update_matches_the_log_odds_formula_and_counts_coverage() -> None:
    b = _belief(0.5)
    b.update([[1, 1], [1, 1], [2, 3]], [1, 1, 0], [0.1, 0.1, 0.2])
    assert b.log_odds[1, 1] == pytest.approx(2 * math.log(9))
    assert b.log_odds[2, 3] == pytest.approx(-math.log(4))
    assert b.coverage[1, 1] == 2 and b.coverage[2, 3] == 1 and b.coverage.sum() == 3
    assert b.covered_mask.sum() == 2


def test_entropy_in_bits() -> None:
    b = _belief(0.5)
    assert b.entropy_bits() == pytest.approx(GRID.n_cells)
    assert b.prior_entropy_bits() == pytest.approx(GRID.n_cells)
    p = np.random.default_rng(0).uniform(0.01, 0.99, size=(3, 8, 10))
    def h(x: float) -> float:
        return -(x * math.log2(x) + (1 - x) * math.log2(1 - x))

    loop = np.array([[[h(x) for x in row] for row in m] for m in p])
    np.testing.assert_allclose(cell_entropy_bits(p), loop, rtol=1e-12)
    np.testing.assert_allclose(entropy_bits(p), loop.sum(axis=(1, 2)), rtol=1e-12)
    np.testing.assert_allclose(entropy_bits_from_log_odds(log_odds_from_prob(p)), loop, rtol=1e-9)
    assert cell_entropy_bits(np.array([0.0, 1.0])).tolist() == [0.0, 0.0]
    assert isinstance(entropy_bits(p[0]), float)


def test_apply_readings_batch_equals_per_map_updates() -> None:
    rng = np.random.default_rng(3)
    lo = rng.normal(size=(4, 8, 10))
    idx = rng.integers(-1, 80, size=(4, 30))
    delta = rng.normal(size=(4, 30))
    out = apply_readings(lo, idx, delta)
    for n in range(4):
        expect = lo[n].ravel().copy()
        for i, d in zip(idx[n], delta[n], strict=True):
            if i >= 0:
                expect[i] += d
        np.testing.assert_allclose(out[n].ravel(), np.clip(expect, -LOG_ODDS_LIMIT, LOG_ODDS_LIMIT))
    assert not np.shares_memory(out, lo)
    same = apply_readings(lo, idx, delta, inplace=True)
    assert same is lo and np.allclose(lo, out)


def test_apply_readings_keeps_float32_and_clamps() -> None:
    lo = np.zeros((2, 3), dtype=np.float32)
    out = apply_readings(lo, np.array([0, 0, 0]), np.float32(10.0))
    assert out.dtype == np.float32 and out[0, 0] == LOG_ODDS_LIMIT
    assert np.all(prob_from_log_odds(out) < 1) and prob_from_log_odds(out).dtype == np.float32


@pytest.mark.parametrize(
    ("lo", "idx", "match"),
    [(np.zeros(5), [0], "shape"), (np.zeros((2, 3)), [6], "outside"), (np.zeros((2, 3)), [0.5], "integer"),
     (np.zeros((2, 2, 3)), [[0]], "flat_idx must have shape")],
)
def test_apply_readings_rejects_bad_input(lo: np.ndarray, idx: list, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        apply_readings(lo, np.asarray(idx), 1.0)


@pytest.mark.parametrize(
    ("cells", "z", "u", "match"),
    [([[8, 0]], [1], [0.1], "outside"), ([[0, -1]], [1], [0.1], "outside"),
     ([[0.0, 1.0]], [1], [0.1], "integer"), ([[0, 1]], [float("nan")], [0.1], "z\\[0\\]"),
     ([[0, 1]], [3], [0.1], "z\\[0\\]"), ([[0, 1]], [1], [0.0], "error_rate"),
     ([[0, 1]], [1], [1.2], "error_rate"), ([[0, 1]], [1], [float("nan")], "error_rate"),
     ([[0, 1], [0, 2]], [1], [0.1], "entries"), ([0, 1], [1], [0.1], "shape")],
)
def test_bad_updates_are_rejected_and_change_nothing(cells: list, z: list, u: list, match: str) -> None:
    b = _belief()
    b.update([[2, 2]], [1], [0.1])
    before = _state(b)
    with pytest.raises(ValueError, match=match):
        b.update(np.asarray(cells), z, u)
    after = _state(b)
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])


def test_update_log_odds_validates() -> None:
    b = _belief()
    with pytest.raises(ValueError, match="not finite"):
        b.update_log_odds([[1, 1]], [float("inf")])
    b.update_log_odds([[1, 1]], [2.0])
    assert b.log_odds[1, 1] == pytest.approx(log_odds_from_prob(0.3) + 2.0)


@pytest.mark.parametrize(
    ("prior", "match"),
    [(np.zeros((8, 10)), "prior_prob\\[0, 0\\]"), (np.ones((8, 10)), "prior_prob"),
     (np.full((8, 10), np.nan), "prior_prob"), (np.full((8, 9), 0.5), "shape"),
     (np.full((8, 10), 1.5), "prior")],
)
def test_bad_priors_are_rejected(prior: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        BeliefMap(GRID, prior)


def test_bad_obstacles_and_threshold_are_rejected() -> None:
    prior = np.full(GRID.shape, 0.5)
    with pytest.raises(ValueError, match="obstacles"):
        BeliefMap(GRID, prior, obstacles=np.zeros((8, 10), dtype=int))
    with pytest.raises(ValueError, match="obstacles"):
        BeliefMap(GRID, prior, obstacles=np.zeros((3, 3), dtype=bool))
    with pytest.raises(ValueError, match="found_threshold"):
        BeliefMap(GRID, prior, found_threshold=1.0)


def test_views_are_read_only_and_copy_is_independent() -> None:
    obstacles = np.zeros(GRID.shape, dtype=bool)
    obstacles[0, :] = True
    b = BeliefMap(GRID, np.full(GRID.shape, 0.4), obstacles=obstacles)
    for arr in (b.log_odds, b.coverage, b.obstacles):
        with pytest.raises(ValueError):
            arr[0, 0] = 1
    c = b.copy()
    c.update([[1, 1]], [1], [0.1])
    assert b.coverage.sum() == 0 and c.coverage.sum() == 1
    assert b.obstacles[0].all()


def test_checkpoint_round_trip_through_npz() -> None:
    obstacles = np.zeros(GRID.shape, dtype=bool)
    obstacles[2:4, 5] = True
    b = BeliefMap(GridSpec((8, 10), 2.0, (5.0, -3.0)), np.full(GRID.shape, 0.2), 0.9, obstacles)
    obs = SensorModel().observe(b.grid, (4, 4))
    b.update(obs.cells, np.ones(len(obs.cells), dtype=np.uint8), obs.error_rate)
    buf = io.BytesIO()
    arrays: dict[str, Any] = b.to_arrays()
    np.savez(buf, **arrays)
    buf.seek(0)
    r = BeliefMap.from_arrays(np.load(buf))
    assert r.grid == b.grid and r.found_threshold == 0.9
    for name in ("log_odds", "coverage", "obstacles", "prior_prob"):
        np.testing.assert_array_equal(getattr(r, name), getattr(b, name))


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [("log_odds", None, "missing field 'log_odds'"), ("coverage", np.zeros((8, 9), np.int64), "'coverage'"),
     ("version", np.array(2), "'version'"), ("log_odds", np.full((8, 10), np.nan), "'log_odds'"),
     ("obstacles", np.zeros((8, 10)), "'obstacles'"), ("coverage", -np.ones((8, 10), np.int64), "negative")],
)
def test_checkpoint_errors_name_the_field(field: str, value: np.ndarray | None, match: str) -> None:
    arrays = _belief().to_arrays()
    if value is None:
        del arrays[field]
    else:
        arrays[field] = value
    with pytest.raises(ValueError, match=match):
        BeliefMap.from_arrays(arrays)


def test_belief_map_and_batch_functions_agree() -> None:
    rng = np.random.default_rng(5)
    prior = rng.uniform(0.05, 0.95, size=GRID.shape)
    b = BeliefMap(GRID, prior)
    batch = np.stack([log_odds_from_prob(prior)] * 2)
    sensor = SensorModel()
    for _ in range(30):
        obs = sensor.observe(GRID, rng.integers(0, 10, size=2))
        z = rng.integers(0, 2, size=len(obs.cells)).astype(np.uint8)
        b.update(obs.cells, z, obs.error_rate)
        flat = obs.cells[:, 0] * GRID.shape[1] + obs.cells[:, 1]
        delta = sensor.log_odds_delta(z, obs.error_rate)
        idx = np.stack([flat, np.full_like(flat, -1)])
        apply_readings(batch, idx, np.stack([delta, delta]), inplace=True)
    np.testing.assert_allclose(b.log_odds, batch[0], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(batch[1], log_odds_from_prob(prior))  # all padding: untouched
    assert b.entropy_bits() == pytest.approx(entropy_bits(prob_from_log_odds(batch[0])))
