"""Environment settings: the shipped YAML, sections, path resolution and named errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.core.observation import ObservationConfig
from companion.core.sensor import SensorConfig
from companion.core.simulate import SearchConfig
from policies.env_config import DEFAULT_ENV_CONFIG, EnvConfig
from policies.reward import RewardConfig


def test_shipped_yaml_is_the_paper_default() -> None:
    cfg = EnvConfig.from_yaml(DEFAULT_ENV_CONFIG)
    assert cfg == EnvConfig()
    assert cfg.search == SearchConfig() and cfg.observation == ObservationConfig()
    assert cfg.reward == RewardConfig()
    assert cfg.lattice_path().name == "paper.json"
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg


def test_sections_are_typed() -> None:
    cfg = EnvConfig.from_dict({"search": {"budget_j": 1000, "altitude_m": 15},
                               "observation": {"scales": [1, 3], "pool": "mean"},
                               "reward": {"target_bonus_total": 35}, "true_sensor": {"ref_half_width_m": 3.5},
                               "world": {"rows": 40}, "max_steps": 50})
    assert cfg.search.budget_j == 1000.0 and cfg.search.altitude_m == 15
    assert cfg.observation.scales == (1, 3) and cfg.reward.target_bonus_total == 35.0
    assert cfg.true_sensor == SensorConfig(ref_half_width_m=3.5) and cfg.world.rows == 40
    assert cfg.max_steps == 50


@pytest.mark.parametrize(("data", "match"), [
    ({"budget_j": 1.0}, r"env\.yaml: unknown key 'budget_j' \(known: lattice, sample_dt_s"),
    ({"search": {"budget": 1.0}}, r"unknown key 'search\.budget' \(known in search: budget_j"),
    ({"search": {"altitude_m": "high"}}, "search.altitude_m: must be a number, got 'high'"),
    ({"search": {"budget_j": -5.0}}, "search.budget_j: must be > 0, got -5.0"),
    ({"search": None}, "search: must be a mapping, got null"),
    ({"observation": {"scales": [0]}}, r"observation\.scales\[0\]: must be >= 1"),
    ({"reward": {"cost_weight": -1}}, "reward.cost_weight: must be >= 0"),
    ({"world": {"rows": 0}}, "world.rows: must be > 0"),
    ({"sensor": {"centre_error": -1.0}}, "sensor.centre_error: must be >= 0"),
    ({"sensor": [1, 2]}, "sensor: must be a mapping, got list"),
    ({"invalid_action": "ignore"}, "invalid_action: must be one of 'noop' or 'raise'"),
    ({"max_steps": 0}, "max_steps: must be >= 1"),
    ({"max_steps": 2.5}, "max_steps: must be an integer"),
    ({"sample_dt_s": 0.0}, "sample_dt_s: must be > 0"),
    ({"world_files": "a.npz"}, "world_files: must be a list"),
    ({"lattice": 3}, "lattice: must be a string, got 3"),
])
def test_bad_settings_are_named(data: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        EnvConfig.from_dict(data, where="env.yaml")


def test_yaml_errors_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "env.yaml"
    path.write_text("reward:\n  bonus: 3\n")
    with pytest.raises(ValueError, match=f"{path}: unknown key 'reward.bonus'"):
        EnvConfig.from_yaml(path)


def test_lattice_names_and_paths(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"no shipped lattice named 'papr' \(shipped: .*'paper'"):
        EnvConfig(lattice="papr").lattice_path()
    with pytest.raises(ValueError, match="no lattice file at"):
        EnvConfig(lattice=str(tmp_path / "missing.json")).lattice_path()
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "env.yaml").write_text("lattice: ../lat.json\nworld_files: [w.npz]\n")
    cfg = EnvConfig.from_yaml(tmp_path / "sub" / "env.yaml")
    assert Path(cfg.lattice) == tmp_path / "sub" / ".." / "lat.json"
    assert cfg.world_files == (str(tmp_path / "sub" / "w.npz"),)


def test_edge_table_is_built_once_per_lattice() -> None:
    cfg = EnvConfig()
    assert cfg.edge_table() is EnvConfig(max_steps=5).edge_table()
    assert cfg.edge_table() is not EnvConfig(sample_dt_s=0.2).edge_table()
