"""The oracle: an upper reference that plans on the ground truth, flown only by the benchmark."""

from __future__ import annotations

import numpy as np
import pytest

from companion.cli.benchmark import parse_planners
from companion.core.search import EdgeTable
from companion.core.sensor import SensorModel
from companion.core.simulate import SearchBatch, SearchConfig
from companion.planners.context import batch_context
from companion.planners.oracle import GroundTruthPlanner, OracleParams, OraclePlanner
from companion.planners.registry import display_name, is_reference, make_planner
from policies.paper_benchmark.report import markdown_table, summarise
from policies.paper_benchmark.run import BenchmarkSpec, run_benchmark, run_episode
from tests.companion.planners.conftest import SMALL, small_world

SEARCH = SearchConfig(budget_j=5000.0)


def _found(name: str, seeds: range, table: EdgeTable) -> list[int]:
    out = []
    for seed in seeds:
        planner = make_planner(name)
        planner.reset(seed)
        world = small_world(seed)
        if isinstance(planner, GroundTruthPlanner):
            planner.set_truth(world.target_mask)
        out.append(run_episode(planner, world, table, SensorModel(), SEARCH).found)
    return out


def test_oracle_beats_the_cheap_baselines_on_small_worlds(table: EdgeTable) -> None:
    seeds = range(2)
    oracle = sum(_found("oracle", seeds, table))
    for name in ("greedy", "lawnmower", "random"):
        assert oracle > sum(_found(name, seeds, table)), name


@pytest.mark.slow
def test_oracle_beats_dp_on_small_worlds(table: EdgeTable) -> None:
    seeds = range(5)
    assert sum(_found("oracle", seeds, table)) > sum(_found("dp", seeds, table))


def test_oracle_needs_the_truth_and_forgets_it_on_reset(table: EdgeTable) -> None:
    world = small_world(1)
    batch = SearchBatch([world], table, SensorModel(), [np.random.default_rng(0)], SEARCH)
    ctx = batch_context(batch)
    oracle = make_planner("oracle")
    assert isinstance(oracle, OraclePlanner) and isinstance(oracle, GroundTruthPlanner)
    with pytest.raises(RuntimeError, match="plans on the ground truth"):
        oracle.choose(ctx)
    oracle.set_truth(world.target_mask)
    assert ctx.valid[oracle.choose(ctx)]
    oracle.reset(2)
    with pytest.raises(RuntimeError, match="set_truth"):
        oracle.choose(ctx)
    with pytest.raises(ValueError, match="bool target mask"):
        oracle.set_truth(world.target_mask.astype(int))
    oracle.set_truth(np.zeros((3, 3), dtype=bool))
    with pytest.raises(RuntimeError, match=r"\(3, 3\) truth for a \(16, 16\) area"):
        oracle.choose(ctx)
    with pytest.raises(ValueError, match="cannot fly a mission"):
        oracle.check_compatible(table.lattice, world.grid)
    with pytest.raises(ValueError, match="distance_weight"):
        OracleParams(distance_weight=-1.0)
    with pytest.raises(ValueError, match="planner 'oracle'"):
        make_planner("oracle", {"no_such_field": 1})


def test_oracle_is_selectable_but_not_in_all_and_labelled_in_the_table(table: EdgeTable) -> None:
    assert "oracle" not in parse_planners("all")
    assert parse_planners("all,oracle")[-1] == "oracle"
    assert is_reference("oracle") and not is_reference("dp")
    assert "cheats" in display_name("oracle")
    spec = BenchmarkSpec(("random", "oracle"), (0, 1), world_config=SMALL, search=SEARCH)
    results = run_benchmark(spec)  # the runner hands the oracle each world's truth
    rows = summarise(results, spec.planners)
    md = markdown_table(rows, spec)
    assert "| Oracle (cheats: knows the targets) |" in md
    assert "plans on the ground truth" in md and "not a competitor" in md
    oracle, rand = rows[1], rows[0]
    assert f"Oracle (cheats: knows the targets) {oracle.search_efficiency_mean:.1f} %" in md
    assert f"best planner, Random, {rand.search_efficiency_mean:.1f} %" in md
