"""Benchmark suites: the shipped files, the loader's refusals, the seed ranges kept apart from
training's, and ``companion benchmark --suite`` flying each suite with the oracle row."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from companion.cli import main
from companion.core.simulate import DEFAULT_BUDGET_J
from companion.worlds import WorldConfig, generate_world
from policies.paper_benchmark.suites import (
    SUITE_SEED_SPAN,
    TRAINING_SEED_RANGES,
    load_suite,
    suite_from_dict,
    suite_names,
    training_seed_clash,
)
from policies.train.config import PPOConfig, TrainConfig, shipped_config, shipped_config_names

GOOD = {"name": "mine", "description": "a test suite", "seed": 30000, "maps": 3, "budget_j": 9000.0,
        "world": {"rows": 20, "cols": 24}}


def test_shipped_suites_are_the_paper_and_two_validation_suites() -> None:
    assert suite_names() == ["nofly60", "paper", "wide40x80"]
    paper = load_suite("paper")
    assert (paper.seed, paper.maps, paper.budget_j, paper.world) == (0, 100, DEFAULT_BUDGET_J, WorldConfig())
    nofly = load_suite("nofly60")
    w = nofly.world
    assert (w.rows, w.cols, w.random_no_fly) == (60, 60, 5)
    assert (w.random_no_fly_side_min, w.random_no_fly_side_max) == (3, 8)
    assert (w.gt_components_min, w.gt_components_max, w.targets_min, w.targets_max) == (6, 8, 20, 58)
    assert nofly.budget_j == 120_000.0 and w.targets_avoid_no_fly
    wide = load_suite("wide40x80")
    assert (wide.world.rows, wide.world.cols, wide.world.random_no_fly) == (40, 80, 0)
    assert wide.budget_j == 80_000.0
    # the rest of each world model is the paper's
    for suite in (nofly, wide):
        assert suite.world.cov_diag_min_cells2 == WorldConfig().cov_diag_min_cells2
        assert suite.world.noise_extra_components == WorldConfig().noise_extra_components


def test_nofly60_worlds_have_their_no_fly_zones_and_no_target_inside_one() -> None:
    suite = load_suite("nofly60")
    for seed in (suite.seed, suite.seed + 1):
        world = generate_world(seed, suite.world)
        assert world.grid.shape == (60, 60) and 20 <= world.n_targets <= 58
        assert world.no_fly.any() and not (world.target_mask & world.no_fly).any()


def test_suite_seed_ranges_meet_neither_each_other_nor_any_training_validation_worlds() -> None:
    suites = [load_suite(name) for name in suite_names()]
    for i, a in enumerate(suites):
        assert training_seed_clash(a.seed_range) is None, a.name
        for b in suites[i + 1:]:
            assert a.seed_range.stop <= b.seed_range.start or b.seed_range.stop <= a.seed_range.start
    validation = [(PPOConfig().validation_seed, PPOConfig().validation_worlds)]
    for name in shipped_config_names():
        config = TrainConfig.from_yaml(shipped_config(name))
        validation.append((config.ppo.validation_seed, config.ppo.validation_worlds))
    for first, count in validation:
        assert training_seed_clash(range(first, first + count)) is not None  # inside a documented range
        for suite in suites:
            assert first + count <= suite.seed_range.start or suite.seed_range.stop <= first, suite.name


def test_training_seed_clash_names_the_range() -> None:
    assert training_seed_clash(range(0, 100)) is None
    assert "A3C runs' validation worlds" in (training_seed_clash(range(4990, 5001)) or "")
    assert "ppo.validation_seed" in (training_seed_clash(range(900_010, 900_020)) or "")
    assert all(first < stop for first, stop, _ in TRAINING_SEED_RANGES)


@pytest.mark.parametrize(("change", "message"), [
    ({"budget": 1.0}, "unknown key 'budget' (known: name, description, seed, maps, budget_j, world)"),
    ({"seed": None}, "seed: must be an integer, got None"),
    ({"seed": -1}, "seed: must be >= 0, got -1"),
    ({"maps": 0}, "maps: must be >= 1, got 0"),
    ({"maps": SUITE_SEED_SPAN + 1}, f"maps: must be <= {SUITE_SEED_SPAN}"),
    ({"budget_j": 0.0}, "budget_j: must be > 0, got 0.0"),
    ({"budget_j": True}, "budget_j: must be a number, got True"),
    ({"name": ""}, "name: must have at least 1 character(s), got ''"),
    ({"world": {"rowz": 3}}, "unknown key 'world.rowz'"),
    ({"world": [1]}, "world: must be a mapping, got list"),
    ({"seed": 4000}, "suite seeds 4000-8999 meet the A3C runs' validation worlds"),
    ({"seed": 899_000}, "meet the PPO trainer's validation worlds"),
])
def test_bad_suites_are_refused_naming_the_key(change: dict[str, object], message: str) -> None:
    data = {**GOOD, **change}
    with pytest.raises(ValueError, match=r"x\.yaml: ") as info:
        suite_from_dict(data, "x.yaml")
    assert message in str(info.value)


def test_missing_keys_and_a_name_that_is_not_the_stem_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="missing required key 'maps'"):
        suite_from_dict({k: v for k, v in GOOD.items() if k != "maps"}, "x")
    path = tmp_path / "other.yaml"
    path.write_text(yaml.safe_dump(GOOD))
    with pytest.raises(ValueError, match="name 'mine' must be the file's stem 'other'"):
        load_suite(path)
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump(GOOD))
    suite = load_suite(tmp_path / "mine.yaml")
    assert (suite.world.rows, suite.world.cols, suite.search.budget_j) == (20, 24, 9000.0)
    with pytest.raises(ValueError, match="no suite named 'nosuch' \\(shipped: nofly60, paper, wide40x80\\)"):
        load_suite("nosuch")


def test_an_unknown_suite_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["benchmark", "--suite", "nosuch", "--out", str(tmp_path / "o")]) == 2
    assert "--suite: no suite named 'nosuch'" in capsys.readouterr().err


def test_flags_override_the_suite_and_seeds_of_training_are_warned_about(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    args = ["benchmark", "--suite", "wide40x80", "--planners", "random", "--maps", "2", "--seed", "5000",
            "--budget-j", "3000", "--workers", "1", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "warning: worlds 5000..5001 include the A3C runs' validation worlds" in err
    doc = json.loads((out / "results.json").read_text())
    assert doc["world_seeds"] == [5000, 5001] and doc["suite"] == "wide40x80, modified"
    assert doc["world_config"]["cols"] == 80 and doc["search"]["budget_j"] == 3000.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "nofly60", "wide40x80"])
def test_every_suite_flies_with_the_oracle_row(name: str, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    suite = load_suite(name)
    out = tmp_path / name
    args = ["benchmark", "--suite", name, "--planners", "oracle,greedy,lawnmower", "--maps", "2",
            "--workers", "2", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    capsys.readouterr()
    table = (out / "table.md").read_text()
    seeds = f"seeds {suite.seed}..{suite.seed + 1}"
    assert f"(suite {name}): 2 worlds ({seeds}), budget {suite.budget_j / 1e3:g} kJ" in table
    assert "| Oracle (cheats: knows the targets) |" in table and "Headroom: Oracle" in table
    # the paper's figures (it has a greedy row) are of its setting only
    assert ("Beside the paper's Table 1" in table) == (name == "paper")
    doc = json.loads((out / "results.json").read_text())
    assert doc["world_config"]["rows"] == suite.world.rows and doc["world_config"]["cols"] == suite.world.cols
    eff = {p: np.mean([r["search_efficiency_pct"] for r in doc["results"] if r["planner"] == p])
           for p in ("oracle", "lawnmower")}
    assert eff["oracle"] > eff["lawnmower"]  # the reference that knows the targets finds more
    with (out / "table.csv").open() as f:
        assert [r["row"] for r in csv.DictReader(f)] == ["oracle", "greedy", "lawnmower"]
