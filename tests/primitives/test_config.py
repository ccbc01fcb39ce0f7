"""Lattice configs: YAML into a typed dataclass; every bad key or value is named."""

from __future__ import annotations

from pathlib import Path

import pytest

from primitives.config import ConfigError, LatticeConfig, config_from_dict, load_config

ROOT = Path(__file__).resolve().parents[2]
GOOD = {"name": "t", "dims": 2, "q": 3, "half_tile_m": 1.0, "v_max_m_s": 2.0, "a_max_m_s2": 2.0, "rho": 100,
        "n_vertices": 4, "n_dense": 64}


def test_shipped_configs_load() -> None:
    paper = load_config(ROOT / "primitives/configs/paper.yaml")
    assert (paper.dims, paper.q, paper.n_vertices, paper.rho) == (2, 3, 20, 1000.0)
    assert paper.max_edges_per_vertex == 80
    assert (paper.half_tile_m, paper.v_max_m_s, paper.a_max_m_s2, paper.tiling) == (1.5, 1.5, 1.5, True)
    agile = load_config(ROOT / "primitives/configs/agile.yaml")
    assert agile.v_max_m_s >= 5 and agile.a_max_m_s2 >= 5 and agile.max_edges_per_vertex == 80


def test_defaults_and_int_to_float() -> None:
    cfg = config_from_dict(GOOD)
    assert isinstance(cfg, LatticeConfig) and isinstance(cfg.rho, float)
    assert cfg.tiling and cfg.edge_cost_factor == 2.0 and cfg.max_edges_per_vertex is None


def test_unknown_key_is_named(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("name: t\nvmax: 3\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: unknown key 'vmax' \(known: name, dims"):
        load_config(path)


def test_missing_key_is_named() -> None:
    bad = dict(GOOD)
    del bad["rho"]
    with pytest.raises(ConfigError, match="missing required key 'rho'"):
        config_from_dict(bad)


@pytest.mark.parametrize(("key", "value"), [
    ("dims", 4), ("q", 1), ("rho", 0), ("v_max_m_s", -1.0), ("n_dense", 100), ("n_vertices", 0),
    ("max_edges_per_vertex", 0), ("stretch", 1.0), ("tiling", "yes"), ("seed", -1), ("t_max_s", "10"),
    ("dispersion_threshold", -5.0), ("name", ""),
])
def test_bad_values_are_named(key: str, value: object) -> None:
    with pytest.raises(ConfigError, match=f"{key}:? must"):
        config_from_dict({**GOOD, key: value})


def test_unreadable_and_invalid_yaml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "absent.yaml")
    path = tmp_path / "bad.yaml"
    path.write_text("name: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(path)
    path.write_text("- a list\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_config(path)
