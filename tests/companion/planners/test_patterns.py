"""The lookahead tables agree exactly with the core's sensing and validity rules."""

from __future__ import annotations

import numpy as np
import pytest

from companion.core.search import EdgeTable, sample_cells
from companion.core.sensor import SensorModel
from companion.planners.context import batch_context
from companion.planners.lookahead import Lookahead, information_values
from companion.planners.patterns import PatternBank, split_position
from tests.companion.planners.conftest import new_batch, small_world


@pytest.mark.slow
def test_patterns_reproduce_valid_actions_footprints_and_end_cells(table: EdgeTable) -> None:
    bank = PatternBank(table, SensorModel().footprint(None, 1.0), 1.0)
    checked = 0
    for seed in range(3):  # with random no-fly rectangles, so the obstacle path is exercised
        world = small_world(seed, rows=24, cols=24, random_no_fly=3)
        batch = new_batch(world, table, budget_j=25_000.0)
        rng = np.random.default_rng(seed)
        while (mask := batch.valid_mask()[0]).any() and checked < 60:
            ctx = batch_context(batch, 0, mask)
            look = Lookahead(bank, ctx, information_values(ctx, bank.levels, 1.0, 0.0))
            root = look.root(ctx.budget_left_j)
            np.testing.assert_array_equal(look.valid(root)[0], mask)
            acts = np.flatnonzero(mask)
            ev = look.evaluate(root, np.zeros(acts.size, dtype=np.int64), acts)
            edges = table.action_table[ctx.vertex, acts]
            starts = np.broadcast_to(ctx.position_ne_m, (acts.size, 2))
            centres, _ = sample_cells(table, ctx.grid, edges, starts)
            fp = batch.footprints(centres)
            for k in range(acts.size):
                want = set(fp.flat[k][fp.flat[k] >= 0].tolist())
                got = set(ev.flat[k][ev.flat[k] < ctx.grid.n_cells].tolist())
                assert got == want, (seed, ctx.vertex, acts[k])
            ends = look.end_cells(root, np.zeros(acts.size, dtype=np.int64), acts)
            want_ends = ctx.grid.cell_of(ctx.position_ne_m + table.displacement_m[edges])
            np.testing.assert_array_equal(ends, want_ends)
            batch.step([int(rng.choice(acts))])
            checked += 1
    assert checked >= 40
    assert len(bank) <= table.lattice.n_vertices  # one pattern per vertex: lattice offsets are exact


def test_split_position_gives_cell_and_offset() -> None:
    from companion.core.frames import GridSpec

    grid = GridSpec((10, 10), cell_m=2.0, origin_ne_m=(100.0, -4.0))
    cell, frac = split_position(grid, np.array([103.0, -0.5]))
    np.testing.assert_array_equal(cell, [1, 1])
    np.testing.assert_allclose(frac, [0.5, 0.75])
