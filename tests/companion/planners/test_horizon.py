"""Greedy and receding-horizon DP: depth 1 is greedy; deeper search sees past the first step."""

from __future__ import annotations

import numpy as np

from companion.core.frames import GridSpec
from companion.core.search import EdgeTable, sample_cells, valid_actions
from companion.core.sensor import SensorModel
from companion.planners.base import PlanningContext
from companion.planners.config import DPParams, GreedyParams
from companion.planners.horizon import dp_planner, greedy_planner
from tests.companion.planners.conftest import ContextFactory


def _crafted(table: EdgeTable, uncertain: np.ndarray, size: int = 24) -> PlanningContext:
    """Hovering at the centre of an area whose belief is certain (1e-4) except ``uncertain``."""
    grid = GridSpec((size, size))
    belief = np.where(uncertain, 0.5, 1e-4)
    pos = grid.center_of(np.array([size // 2, size // 2]))
    blocked = np.zeros(grid.shape, dtype=bool)
    valid = valid_actions(table, grid, [0], pos[None], [1e9], blocked)[0]
    return PlanningContext(grid=grid, belief=belief, prior=belief.copy(),
                           coverage=np.zeros(grid.shape, np.int64), obstacles=blocked, vertex=0,
                           position_ne_m=pos, budget_left_j=1e9, valid=valid, table=table,
                           sensor=SensorModel())


def _seen(ctx: PlanningContext, action: int) -> set[int]:
    """Flat cells one primitive's frames see: a footprint around every visited sample cell."""
    edge = ctx.table.action_table[ctx.vertex, action]
    centres, _ = sample_cells(ctx.table, ctx.grid, np.array([edge]), ctx.position_ne_m[None])
    offsets = ctx.sensor.footprint(None, ctx.grid.cell_m).offsets
    rows, cols = ctx.grid.shape
    out = set()
    for c in centres[0][centres[0] >= 0]:
        for di, dj in offsets:
            i, j = c // cols + di, c % cols + dj
            if 0 <= i < rows and 0 <= j < cols:
                out.add(int(i * cols + j))
    return out


def test_dp_depth_one_is_greedy(make_context: ContextFactory) -> None:
    weights = {"belief_weight": 0.7, "entropy_weight": 1.3, "cost_per_kj": 0.4}
    greedy = greedy_planner(GreedyParams(**weights))
    dp1 = dp_planner(DPParams(depth=1, exhaustive_depth=1, **weights))
    for seed in range(4):
        _, ctx = make_context(seed=seed, steps=seed + 1)
        np.testing.assert_allclose(dp1.scores(ctx), greedy.scores(ctx))
        assert dp1.choose(ctx) == greedy.choose(ctx)


def test_greedy_and_dp1_pick_the_primitive_that_sees_most_of_the_uncertain_stripe(table: EdgeTable) -> None:
    stripe = np.zeros((24, 24), dtype=bool)
    stripe[14:17, :] = True  # three uncertain rows just north of the start
    ctx = _crafted(table, stripe)
    valid = np.flatnonzero(ctx.valid)
    flat = set(np.flatnonzero(stripe.reshape(-1)).tolist())
    overlap = np.array([len(_seen(ctx, int(a)) & flat) for a in valid])
    best = set(valid[overlap == overlap.max()].tolist())
    no_cost = {"cost_per_kj": 0.0, "belief_weight": 0.0}
    assert greedy_planner(GreedyParams(**no_cost)).choose(ctx) in best
    assert dp_planner(DPParams(depth=1, exhaustive_depth=1, **no_cost)).choose(ctx) in best


def test_deeper_search_heads_for_information_one_primitive_cannot_reach(table: EdgeTable) -> None:
    ctx = _crafted(table, np.zeros((24, 24), dtype=bool))
    valid = np.flatnonzero(ctx.valid)
    reach = set().union(*(_seen(ctx, int(a)) for a in valid))
    far = np.zeros((24, 24), dtype=bool)
    far[10:14, 22:24] = True  # east, beyond every single primitive's footprints
    assert not reach & set(np.flatnonzero(far.reshape(-1)).tolist())
    ctx = _crafted(table, far)
    greedy = greedy_planner(GreedyParams(belief_weight=0.0, cost_per_kj=0.0))
    dp2 = dp_planner(DPParams(depth=2, exhaustive_depth=2, cost_per_kj=0.0))
    one = np.nanmax(greedy.scores(ctx))
    assert one < 1.0  # one step learns almost nothing anywhere
    scores = dp2.scores(ctx)
    assert np.nanmax(scores) > one + 1.5  # two steps reach some of the uncertain cells (1 bit each)
    a = dp2.choose(ctx)
    end = ctx.position_ne_m + table.displacement_m[table.action_table[0, a]]
    assert end[1] > ctx.position_ne_m[1] + 1.0  # ... so the first step already goes east


def test_depth_three_beam_never_scores_below_depth_two(make_context: ContextFactory) -> None:
    _, ctx = make_context(seed=9, steps=2)
    d2 = dp_planner(DPParams(depth=2, exhaustive_depth=2, cost_per_kj=0.0)).scores(ctx)
    d3 = dp_planner(DPParams(depth=3, exhaustive_depth=2, beam_per_action=2, cost_per_kj=0.0)).scores(ctx)
    ok = np.isfinite(d2)
    np.testing.assert_array_equal(np.isfinite(d3), ok)
    assert np.all(d3[ok] >= d2[ok] - 1e-9)  # a third primitive never has negative value without cost
