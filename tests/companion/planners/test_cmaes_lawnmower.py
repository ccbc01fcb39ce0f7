"""CMA-ES executes the best plan it evaluated; the lawnmower sweeps lane by lane."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from companion.core.search import EdgeTable
from companion.core.sensor import SensorModel
from companion.core.simulate import SearchBatch, SearchConfig
from companion.planners.base import PlanningContext
from companion.planners.cmaes import CMAESPlanner
from companion.planners.config import CMAESParams, LawnmowerParams
from companion.planners.context import batch_context
from companion.planners.lawnmower import LawnmowerPlanner, sweep_path
from companion.planners.lookahead import CellValues, Lookahead, information_values
from companion.worlds import WorldConfig, generate_world
from tests.companion.planners.conftest import ContextFactory, new_batch, small_world


class _Recording(CMAESPlanner):
    """Records every candidate CMA-ES evaluated."""

    def __init__(self, params: CMAESParams) -> None:
        super().__init__(params)
        self.seen: list[tuple[NDArray[np.float64], NDArray[np.int64]]] = []

    def decode(self, look: Lookahead, ctx: PlanningContext,
               desired_m: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        values, seqs = super().decode(look, ctx, desired_m)
        self.seen.append((values.copy(), seqs.copy()))
        return values, seqs


def test_cmaes_executes_the_best_plan_it_evaluated(table: EdgeTable) -> None:
    planner = _Recording(CMAESParams(population=12, max_generations=6, tol_generations=6))
    planner.reset(5)
    batch = new_batch(small_world(8), table, budget_j=30_000.0)
    first = planner.choose(batch_context(batch, 0))
    values = np.concatenate([v for v, _ in planner.seen])
    seqs = np.concatenate([s for _, s in planner.seen])
    plan = planner.last_plan
    assert plan is not None and planner.generations_run == 6
    assert plan.value == values.max()
    np.testing.assert_array_equal(plan.actions, seqs[int(np.argmax(values))])
    assert first == plan.actions[0]
    # re-scoring the executed plan gives its recorded value
    ctx = batch_context(batch, 0)
    look = Lookahead(planner.bank_for(ctx), ctx, _values(planner, ctx))
    rescored, actions = _score(planner, look, ctx, plan.actions)
    np.testing.assert_array_equal(actions, plan.actions)
    assert rescored == pytest.approx(plan.value, rel=1e-9)
    # the rest of the plan is flown as planned, without replanning
    flown = [first]
    batch.step([first])
    evaluated = len(planner.seen)
    for _ in range(int(np.sum(plan.actions >= 0)) - 1):
        a = planner.choose(batch_context(batch, 0))
        flown.append(a)
        batch.step([a])
    assert len(planner.seen) == evaluated
    np.testing.assert_array_equal(flown, plan.actions[plan.actions >= 0])
    planner.choose(batch_context(batch, 0))  # plan used up: a new one
    assert len(planner.seen) > evaluated


def _values(planner: CMAESPlanner, ctx: PlanningContext) -> CellValues:
    p = planner.params
    return information_values(ctx, planner.bank_for(ctx).levels, p.entropy_weight, p.belief_weight)


def _score(planner: CMAESPlanner, look: Lookahead, ctx: PlanningContext,
           actions: NDArray[np.int64]) -> tuple[float, NDArray[np.int64]]:
    """Value of a fixed action sequence, via desired displacements that decode to exactly it."""
    table, vertex, pos = ctx.table, int(ctx.vertex), np.asarray(ctx.position_ne_m, dtype=np.float64)
    desired = np.zeros((1, actions.size, 2))
    for t, a in enumerate(actions):
        if a < 0:
            desired[0, t:] = 1e6  # nothing valid is that far: decoding must not add steps
            break
        e = table.action_table[vertex, a]
        desired[0, t] = table.displacement_m[e]
        vertex, pos = int(table.lattice.edge_to[e]), pos + table.displacement_m[e]
    values, seqs = CMAESPlanner.decode(planner, look, ctx, desired)
    return float(values[0]), seqs[0]


def test_cmaes_replans_when_the_vehicle_leaves_the_plan(make_context: ContextFactory) -> None:
    batch, ctx = make_context(seed=3)
    planner = _Recording(CMAESParams(population=8, max_generations=3, tol_generations=3))
    planner.reset(1)
    a = planner.choose(ctx)
    plan = planner.last_plan
    assert plan is not None
    other = int(next(x for x in np.flatnonzero(ctx.valid) if x != a))
    batch.step([other])  # something else flew
    n = len(planner.seen)
    planner.choose(batch_context(batch, 0))
    assert len(planner.seen) > n


def _lane_of(north_m: float, lanes: NDArray[np.float64]) -> int:
    return int(np.argmin(np.abs(lanes - north_m)))


def test_sweep_path_covers_the_area_with_footprint_spaced_lanes() -> None:
    grid = WorldConfig().grid
    path = sweep_path(grid, "east", 5.0, 2.5, np.array([1.0, 29.0]))
    np.testing.assert_allclose(path[0], [2.5, 27.5])  # starts at the corner nearest the vehicle
    lanes = np.unique(path[:, 0])
    np.testing.assert_allclose(lanes, [2.5, 7.5, 12.5, 17.5, 22.5, 27.5])
    assert set(np.unique(path[:, 1]).tolist()) == {2.5, 27.5}


def test_lawnmower_sweeps_lane_by_lane_and_covers_the_area(table: EdgeTable) -> None:
    world = generate_world(4, WorldConfig())
    batch = SearchBatch([world], table, SensorModel(), [np.random.default_rng(0)],
                        SearchConfig(budget_j=120_000.0))
    planner = LawnmowerPlanner(LawnmowerParams())
    planner.reset(0)
    lanes = np.array([2.5, 7.5, 12.5, 17.5, 22.5, 27.5])
    visited = []
    while planner.sweeps_done == 0 and batch.valid_mask()[0].any():
        a = planner.choose(batch_context(batch, 0))
        batch.step([a])
        visited.append(_lane_of(float(batch.position_ne_m[0, 0]), lanes))
    assert planner.sweeps_done == 1, "one sweep should fit twice the paper's budget"
    order = np.array(visited[:-1])  # the last step already belongs to the next sweep
    start = int(np.flatnonzero((order == 0) | (order == lanes.size - 1))[0])  # the path's first lane
    sweep = order[start:]
    direction = 1 if sweep[0] == 0 else -1
    assert np.all(np.diff(sweep) * direction >= -1)  # lane after lane (one lane of overshoot at most)
    assert sweep[-1] == (lanes.size - 1 if direction == 1 else 0)  # ... to the last lane
    covered = (batch.coverage[0] > 0).mean()
    assert covered > 0.95
