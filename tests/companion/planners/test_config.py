"""Planner parameters: the shipped YAML, typed loading, clear errors; the registry."""

from __future__ import annotations

import dataclasses
import textwrap
from pathlib import Path

import pytest

from companion.configs import default_config_path, load_yaml_mapping
from companion.planners import Planner
from companion.planners.config import PARAM_TYPES, CMAESParams, DPParams, GreedyParams, PlannersConfig
from companion.planners.registry import PLANNER_NAMES, check_planner_name, make_planner


def test_shipped_yaml_lists_every_parameter_at_its_default() -> None:
    doc = load_yaml_mapping(default_config_path("planners"))
    assert set(doc) == set(PARAM_TYPES) == set(PLANNER_NAMES)
    for name, cls in PARAM_TYPES.items():
        assert (doc[name] or {}) == dataclasses.asdict(cls()), name
    assert PlannersConfig.from_yaml() == PlannersConfig()


def _yaml(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "planners.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def test_yaml_overrides_take_effect(tmp_path: Path) -> None:
    cfg = PlannersConfig.from_yaml(_yaml(tmp_path, """
        dp: {depth: 2, cost_per_kj: 1.5}
        cmaes: {population: 32}
    """))
    assert cfg.for_planner("dp") == DPParams(depth=2, cost_per_kj=1.5)
    assert cfg.for_planner("cmaes").population == 32
    assert cfg.for_planner("greedy") == GreedyParams()
    assert make_planner("dp", cfg).spec.depth == 2  # type: ignore[attr-defined]


@pytest.mark.parametrize(("text", "message"), [
    ("greedi: {}", "unknown key 'greedi' \\(known: greedy, dp"),
    ("dp: {depht: 2}", "unknown key 'dp.depht' \\(known in dp: depth, exhaustive_depth"),
    ("dp: {depth: two}", "dp.depth: must be an integer, got 'two'"),
    ("dp: {depth: 9}", "dp.depth: must be <= 6, got 9"),
    ("dp: {depth: 2, exhaustive_depth: 3}", "dp: exhaustive_depth must be in \\[1, depth\\], got 3"),
    ("greedy: {cost_per_kj: -1}", "greedy.cost_per_kj: must be >= 0, got -1"),
    ("cmaes: {execute_steps: 6}", "cmaes: execute_steps must be in \\[1, horizon\\], got 6"),
    ("lawnmower: {lane_axis: up}", "lawnmower.lane_axis: must be one of 'east' or 'north', got 'up'"),
    ("random: {seed: 1}", "unknown key 'random.seed'"),
    ("- dp", "expected a mapping at the top level"),
])
def test_bad_planner_yaml_names_the_problem(tmp_path: Path, text: str, message: str) -> None:
    path = _yaml(tmp_path, text)
    with pytest.raises(ValueError, match=message) as info:
        PlannersConfig.from_yaml(path)
    assert str(path) in str(info.value)


def test_make_planner_takes_dataclasses_mappings_or_nothing() -> None:
    for name in PLANNER_NAMES:
        assert isinstance(make_planner(name), Planner)
    assert make_planner("cmaes", CMAESParams(population=8)).params.population == 8  # type: ignore[attr-defined]
    assert make_planner("cmaes", {"population": 9}).params.population == 9  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match=r"unknown key 'cmaes\.pop'"):
        make_planner("cmaes", {"pop": 9})
    with pytest.raises(ValueError, match="takes GreedyParams, a mapping or a PlannersConfig, got DPParams"):
        make_planner("greedy", DPParams())


def test_unknown_planner_names_list_the_known_ones() -> None:
    with pytest.raises(ValueError, match="unknown planner 'astar'; known planners: greedy, dp, cmaes"):
        make_planner("astar")
    with pytest.raises(ValueError, match="cannot import module 'no_such_module'"):
        check_planner_name("no_such_module:factory")
    with pytest.raises(ValueError, match="has no callable 'nope'"):
        check_planner_name("companion.planners.registry:nope")


def test_plugin_planners_load_by_module_and_factory() -> None:
    planner = make_planner("tests.companion.planners.test_config:make_plugin", {"k": 1})
    assert planner.name == "plugin"
    with pytest.raises(ValueError, match="returned int, not a Planner"):
        make_planner("tests.companion.planners.test_config:not_a_planner")


class _Plugin:
    name = "plugin"

    def reset(self, seed: int | None = None) -> None: ...

    def choose(self, ctx: object) -> int:
        return 0


def make_plugin(params: object) -> _Plugin:
    assert params == {"k": 1}
    return _Plugin()


def not_a_planner(params: object) -> int:
    return 3
