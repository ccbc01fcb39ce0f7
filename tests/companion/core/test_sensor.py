"""Sensor model: the paper's default footprint, altitude/distance dependence, readings, errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.configs import default_config_path
from companion.core.frames import GridSpec
from companion.core.sensor import SensorConfig, SensorModel, log_odds_delta, sample_readings

GRID = GridSpec((30, 30))


def test_default_is_the_papers_5x5_footprint_exactly() -> None:
    fp = SensorModel().footprint()
    assert fp.offsets.shape == (25, 2) and fp.offsets.dtype == np.int64
    cheb = np.max(np.abs(fp.offsets), axis=1)
    np.testing.assert_allclose(fp.error_rate, 0.01 + 0.1 * cheb, rtol=0, atol=1e-15)
    assert set(np.round(fp.error_rate, 12)) == {0.01, 0.11, 0.21}
    assert fp.offsets.min() == -2 and fp.offsets.max() == 2


def test_footprint_grows_and_gets_noisier_with_altitude() -> None:
    model = SensorModel()
    radii = [model.radius_cells(h) for h in (2.0, 5.0, 10.0, 20.0, 40.0)]
    assert radii == [0, 1, 2, 5, 10]
    centre = [float(model.error_rate_at([[0, 0]], h)[0]) for h in (10.0, 20.0, 40.0)]
    assert centre[0] == pytest.approx(0.01) and centre[0] < centre[1] < centre[2]
    fixed = SensorModel(dataclasses.replace(SensorConfig(), footprint_scales_with_altitude=False))
    assert fixed.radius_cells(40.0) == 2


def test_error_grows_with_distance_from_centre_and_is_clipped() -> None:
    model = SensorModel()
    u = model.error_rate_at([[0, 0], [0, 1], [3, 0], [100, 100]], 10.0)
    assert u[0] < u[1] < u[2] and u[3] == pytest.approx(model.config.max_error_rate)
    assert np.all(model.error_rate_at([[0, 0]], 2.0) >= model.config.min_error_rate)


def test_euclidean_metric_and_cell_size() -> None:
    model = SensorModel(dataclasses.replace(SensorConfig(), distance_metric="euclidean"))
    assert model.error_rate_at([[1, 1]], 10.0)[0] == pytest.approx(0.01 + 0.1 * math.sqrt(2))
    coarse = SensorModel().footprint(10.0, cell_m=2.0)  # 2.5 m half-width covers 1 ring of 2 m cells
    assert coarse.offsets.shape == (9, 2)
    np.testing.assert_allclose(np.unique(coarse.error_rate), [0.01, 0.21])


def test_observe_clips_to_the_area_and_accepts_positions() -> None:
    model = SensorModel()
    corner = model.observe(GRID, (0, 0))
    assert corner.cells.shape == (9, 2) and GRID.contains_cells(corner.cells).all()
    assert model.observe(GRID, (-10, -10)).cells.shape == (0, 2)
    by_pos = model.observe(GRID, position_ne_m=(15.7, 3.2))
    by_cell = model.observe(GRID, (15, 3))
    np.testing.assert_array_equal(by_pos.cells, by_cell.cells)
    with pytest.raises(ValueError, match="exactly one"):
        model.observe(GRID, (1, 1), position_ne_m=(1.0, 1.0))
    with pytest.raises(ValueError, match="position_ne_m"):
        model.observe(GRID, position_ne_m=(float("nan"), 1.0))


def test_observe_batch_matches_observe() -> None:
    model = SensorModel()
    centres = np.array([[0, 0], [15, 15], [29, 3]])
    batch = model.observe_batch(GRID, centres)
    for m, c in enumerate(centres):
        single = model.observe(GRID, c)
        flat = single.cells[:, 0] * 30 + single.cells[:, 1]
        np.testing.assert_array_equal(batch.flat_idx[m][batch.flat_idx[m] >= 0], flat)


@pytest.mark.parametrize("altitude", [1.0, 61.0, float("nan"), float("inf")])
def test_bad_altitude_is_rejected(altitude: float) -> None:
    with pytest.raises(ValueError, match="altitude_m"):
        SensorModel().footprint(altitude)


def test_sample_readings_follow_the_error_rate() -> None:
    rng = np.random.default_rng(0)
    truth = np.zeros(200_000, dtype=bool)
    truth[:100_000] = True
    z = sample_readings(truth, np.full(truth.size, 0.2), rng)
    assert z.dtype == np.uint8
    assert np.mean(z[:100_000] == 0) == pytest.approx(0.2, abs=0.005)
    assert np.mean(z[100_000:] == 1) == pytest.approx(0.2, abs=0.005)
    again = sample_readings(truth, np.full(truth.size, 0.2), np.random.default_rng(0))
    np.testing.assert_array_equal(z, again)


def test_log_odds_delta_values() -> None:
    d = log_odds_delta([1, 0], [0.01, 0.21])
    np.testing.assert_allclose(d, [math.log(99), -math.log(0.79 / 0.21)])


@pytest.mark.parametrize(
    ("z", "u", "match"),
    [([2], [0.1], "z\\[0\\]"), ([float("nan")], [0.1], "z\\[0\\]"), ([1], [0.0], "error_rate\\[0\\]"),
     ([1], [1.0], "error_rate\\[0\\]"), ([1], [float("nan")], "error_rate"), ([1, 0], [0.1], "shape")],
)
def test_log_odds_delta_rejects_bad_input(z: list, u: list, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        log_odds_delta(z, u)


def test_sample_readings_rejects_bad_input() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="bool"):
        sample_readings(np.array([1, 0]), [0.1, 0.1], rng)
    with pytest.raises(ValueError, match="error_rate\\[1\\]"):
        sample_readings(np.array([True, False]), [0.1, 1.5], rng)


def test_model_mismatch_uses_true_footprint_and_assumed_errors() -> None:
    belief_model = SensorModel()
    true_model = SensorModel(dataclasses.replace(SensorConfig(), ref_half_width_m=1.5, centre_error=0.2))
    truth = np.zeros(GRID.shape, dtype=bool)
    obs = belief_model.simulate_observation(GRID, truth, (10, 10), 10.0, np.random.default_rng(1), true_model)
    assert obs.cells.shape == (9, 2)  # the true camera sees 3 x 3
    np.testing.assert_allclose(obs.error_rate, belief_model.error_rate_at(obs.cells - [10, 10], 10.0))
    same = belief_model.simulate_observation(GRID, truth, (10, 10), None, np.random.default_rng(1))
    assert same.cells.shape == (25, 2)


def test_config_rejects_unknown_keys_bad_types_and_ranges() -> None:
    with pytest.raises(ValueError, match="'fov_deg'"):
        SensorConfig.from_dict({"fov_deg": 60})
    with pytest.raises(ValueError, match="centre_error"):
        SensorConfig.from_dict({"centre_error": "low"})
    with pytest.raises(ValueError, match="max_error_rate"):
        SensorConfig(max_error_rate=0.6)
    with pytest.raises(ValueError, match="distance_metric"):
        SensorConfig(distance_metric="manhattan")
    with pytest.raises(ValueError, match="ref_altitude_m"):
        SensorConfig(ref_altitude_m=100.0)


def test_shipped_yaml_is_the_default() -> None:
    assert SensorConfig.from_yaml(default_config_path("sensor")) == SensorConfig()
