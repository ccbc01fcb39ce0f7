"""Scenario randomisation (policies.env_config.ScenarioConfig / draw_scenario / scenario_env)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from companion.core.sensor import SensorConfig
from policies.batched_env import BatchedSearchEnv
from policies.env_config import (
    EnvConfig,
    ScenarioConfig,
    draw_env,
    draw_scenario,
    scenario_budget_j,
    scenario_env,
)


def _draws(n: int, seed: int = 0) -> list:
    cfg, sensor = ScenarioConfig(enabled=True), SensorConfig()
    rng = np.random.default_rng(seed)
    return [draw_scenario(cfg, sensor, rng) for _ in range(n)]


def test_default_env_config_is_the_paper_setting_and_round_trips() -> None:
    c = EnvConfig()
    assert not c.scenario.enabled
    assert EnvConfig.from_dict(c.to_dict()) == c
    on = EnvConfig.from_dict({"scenario": {"enabled": True, "rows_max": 40}})
    assert on.scenario.enabled and on.scenario.rows_max == 40
    assert EnvConfig.from_dict(on.to_dict()) == on


def test_draws_respect_the_ranges() -> None:
    sensor = SensorConfig()
    draws = _draws(300)
    for s in draws:
        assert 20 <= s.rows <= 80 and 20 <= s.cols <= 80
        assert 0 <= s.no_fly <= 6
        assert 3 <= s.no_fly_side_min <= s.no_fly_side_max <= max(3, min(s.rows, s.cols) // 3)
        assert sensor.min_altitude_m <= s.altitude_m <= sensor.max_altitude_m
        assert 0.5 <= s.coverage <= 0.9
        assert s.budget_j == pytest.approx(scenario_budget_j(ScenarioConfig(), sensor, s.rows, s.cols,
                                                             s.altitude_m, s.coverage))
    assert any(s.rows != s.cols for s in draws)
    assert {s.no_fly for s in draws} == set(range(7))


def test_same_seed_same_scenarios_other_seed_others() -> None:
    assert _draws(20, seed=5) == _draws(20, seed=5)
    assert _draws(20, seed=5) != _draws(20, seed=6)


def test_paper_point_is_in_the_distribution_and_gives_40_kj() -> None:
    cfg, sensor = ScenarioConfig(), SensorConfig()
    lo, hi = cfg.altitude_range_m(sensor)
    assert cfg.rows_min <= 30 <= cfg.rows_max and cfg.cols_min <= 30 <= cfg.cols_max
    assert cfg.no_fly_min == 0 and lo <= sensor.ref_altitude_m <= hi
    assert cfg.coverage_min <= 0.81 <= cfg.coverage_max
    assert scenario_budget_j(cfg, sensor, 30, 30, sensor.ref_altitude_m, 0.81) == pytest.approx(40_000.0)
    point = ScenarioConfig(enabled=True, rows_min=30, rows_max=30, cols_min=30, cols_max=30, no_fly_max=0,
                           altitude_min_m=10.0, altitude_max_m=10.0, coverage_min=0.81, coverage_max=0.81)
    s = draw_scenario(point, sensor, np.random.default_rng(1))
    env = scenario_env(EnvConfig(scenario=point), s)
    paper = EnvConfig()
    assert env.world == paper.world and env.search.budget_j == pytest.approx(paper.search.budget_j)
    assert env.search.altitude_m == pytest.approx(10.0) and not env.scenario.enabled


def test_budget_scales_with_area_and_footprint() -> None:
    cfg, sensor = ScenarioConfig(), SensorConfig()
    small = scenario_budget_j(cfg, sensor, 20, 20, 10.0, 0.8)
    assert scenario_budget_j(cfg, sensor, 40, 20, 10.0, 0.8) == pytest.approx(2 * small)
    assert scenario_budget_j(cfg, sensor, 20, 20, 20.0, 0.8) < small  # wider footprint, fewer lanes


@pytest.mark.parametrize("bad", [{"rows_min": 90}, {"no_fly_max": -1}, {"coverage_min": 0.0},
                                 {"coverage_min": 0.9, "coverage_max": 0.5}, {"altitude_min_m": -2.0},
                                 {"enabled": "yes"}, {"lawnmower_j_per_cell": 0}, {"base_share": 1.5},
                                 {"base_share": -0.1}])
def test_bad_scenario_configs_are_rejected(bad: dict) -> None:
    with pytest.raises(ValueError, match="ScenarioConfig"):
        ScenarioConfig(**bad)


def test_altitude_outside_the_sensor_range_is_rejected_at_draw() -> None:
    cfg = ScenarioConfig(altitude_min_m=1.0, altitude_max_m=5.0)
    with pytest.raises(ValueError, match="sensor model's range"):
        draw_scenario(cfg, SensorConfig(), np.random.default_rng(0))


def test_a_drawn_scenario_plays_in_the_batched_env() -> None:
    cfg = ScenarioConfig(enabled=True, rows_min=20, rows_max=24, cols_min=36, cols_max=40, no_fly_min=3,
                         no_fly_max=3, altitude_min_m=8.0, altitude_max_m=12.0)
    s = draw_scenario(cfg, SensorConfig(), np.random.default_rng(3))
    env_cfg = scenario_env(dataclasses.replace(EnvConfig(), scenario=cfg), s)
    env = BatchedSearchEnv(4, env_cfg)
    obs, _ = env.reset(seed=0)
    assert env.rows.prior.shape == (4, s.rows, s.cols)
    base = BatchedSearchEnv(4, EnvConfig())
    base_obs, _ = base.reset(seed=0)
    assert {k: v.shape for k, v in obs.items()} == {k: v.shape for k, v in base_obs.items()}
    assert obs["maps"][:, 1].max() == 1.0  # obstacles (no-fly or outside) in view
    rng = np.random.default_rng(0)
    for _ in range(5):
        mask = env.action_masks()
        acts = np.array([rng.choice(np.flatnonzero(m)) for m in mask])
        obs, reward, *_ = env.step(acts)
        assert np.isfinite(reward).all()


def test_base_share_mixes_the_configured_scenario_into_the_draws() -> None:
    base = dataclasses.replace(EnvConfig(), scenario=ScenarioConfig(enabled=True, base_share=0.3))
    rng = np.random.default_rng(7)
    envs = [draw_env(base, rng) for _ in range(400)]
    paper = [e for e in envs if e.world == base.world]
    assert all(not e.scenario.enabled for e in envs)
    assert 0.22 < len(paper) / len(envs) < 0.38  # binomial(400, 0.3): +-4 sigma
    assert all(e.search == base.search for e in paper)
    assert len({(e.world.rows, e.world.cols) for e in envs}) > 50  # the others are drawn areas
    again = np.random.default_rng(7)
    assert [draw_env(base, again) for _ in range(400)] == envs


def test_without_a_base_share_draw_env_is_the_plain_draw() -> None:
    cfg = dataclasses.replace(EnvConfig(), scenario=ScenarioConfig(enabled=True))
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    for _ in range(10):
        assert draw_env(cfg, a) == scenario_env(cfg, draw_scenario(cfg.scenario, cfg.sensor, b))
