"""Planner decision speed: the vectorized lookahead vs a per-sequence loop over the core's functions.

    .venv/bin/python -m benchmarks.planners [--json out/bench/planners.json]

Baseline (same run): the way the reference implementation planned -- one candidate sequence at
a time, each primitive's frame centres from ``search.sample_cells``, its footprint cells from
the sensor model, the next node's valid actions from ``search.valid_actions``, and the utility
(expected entropy reduction capped per cell) summed over the union of the cells the sequence
sees. Candidates: ``greedy`` (depth 1) and ``dp`` at depth 2 (exhaustive, as the baseline) on
the paper's 30 x 30 world from its start node. Both sides make the same decision (checked), so
the ratio is decisions per second. The CMA-ES line reports plan time only (no baseline).
"""

from __future__ import annotations

import argparse
from functools import partial
from pathlib import Path

import numpy as np

from benchmarks._common import Timing, report, time_call
from companion.core.belief import cell_entropy_bits
from companion.core.search import build_edge_table, sample_cells, valid_actions
from companion.core.sensor import SensorModel
from companion.core.simulate import SearchBatch
from companion.planners.base import PlanningContext
from companion.planners.config import CMAESParams, DPParams, GreedyParams
from companion.planners.context import batch_context
from companion.planners.lookahead import reading_gain_bits
from companion.planners.registry import make_planner
from companion.worlds import generate_world
from primitives.lattice import Lattice

PAPER = Path(__file__).resolve().parents[1] / "primitives" / "data" / "paper.json"


def _cells(ctx: PlanningContext, vertex: int, pos: np.ndarray, action: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat footprint cells and their error-level index of one primitive (repeats kept)."""
    fp = ctx.sensor.footprint(ctx.altitude_m, ctx.grid.cell_m)
    edge = ctx.table.action_table[vertex, action]
    centres, _ = sample_cells(ctx.table, ctx.grid, np.array([edge]), pos[None])
    rows, cols = ctx.grid.shape
    c = centres[0][centres[0] >= 0]
    i = (c // cols)[:, None] + fp.offsets[:, 0]
    j = (c % cols)[:, None] + fp.offsets[:, 1]
    ok = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
    return (i * cols + j)[ok], np.broadcast_to(fp.error_rate, i.shape)[ok]


def naive_scores(ctx: PlanningContext, depth: int, cost_per_kj: float) -> np.ndarray:
    """Baseline: best sequence value per first action, one sequence at a time."""
    b = np.asarray(ctx.belief).reshape(-1)
    h = cell_entropy_bits(b)
    table = ctx.table
    out = np.full(table.n_actions, -np.inf)

    def value(cells: list[np.ndarray], rates: list[np.ndarray]) -> float:
        flat, u = np.concatenate(cells), np.concatenate(rates)
        gains = np.zeros(b.size)
        for level in np.unique(u):
            sel = flat[u == level]
            np.add.at(gains, sel, reading_gain_bits(b[sel], np.array([level]))[:, 0])
        return float(np.minimum(h, gains).sum())

    def walk(vertex: int, pos: np.ndarray, budget: float, seq: list[int], cells: list[np.ndarray],
             rates: list[np.ndarray], cost: float) -> float:
        if len(seq) == depth:
            return value(cells, rates) - cost
        mask = ctx.valid if not seq else valid_actions(table, ctx.grid, [vertex], pos[None], [budget],
                                                       ctx.obstacles)[0]
        best = -np.inf if mask.any() else value(cells, rates) - cost
        for a in np.flatnonzero(mask):
            e = table.action_table[vertex, a]
            c, r = _cells(ctx, vertex, pos, int(a))
            v = walk(int(table.lattice.edge_to[e]), pos + table.displacement_m[e], budget - table.energy_j[e],
                     [*seq, int(a)], [*cells, c], [*rates, r], cost + cost_per_kj * table.energy_j[e] / 1e3)
            best = max(best, v)
            if not seq:
                out[a] = v
        return best

    walk(int(ctx.vertex), np.asarray(ctx.position_ne_m, dtype=np.float64), ctx.budget_left_j, [], [], [], 0.0)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args()
    table = build_edge_table(Lattice.load(PAPER))
    world = generate_world(0)
    batch = SearchBatch([world], table, SensorModel(), [np.random.default_rng(0)])
    ctx = batch_context(batch, 0)
    rows: list[tuple[str, Timing, Timing, float]] = []
    for label, name, params, depth in (
            ("greedy decision (depth 1)", "greedy", GreedyParams(belief_weight=0.0), 1),
            ("dp decision (depth 2, exhaustive)", "dp", DPParams(depth=2, exhaustive_depth=2), 2)):
        planner = make_planner(name, params)
        planner.choose(ctx)  # build the per-vertex tables once (cached for the whole search)
        base_scores = naive_scores(ctx, depth, params.cost_per_kj)
        fast_scores = planner.scores(ctx)  # type: ignore[attr-defined]
        ok = np.isfinite(base_scores)
        assert np.allclose(base_scores[ok], fast_scores[ok]), f"{name}: vectorized and loop scores differ"
        cand = time_call(f"{name} vectorized", partial(planner.choose, ctx))
        base = time_call(f"{name} per-sequence loop", partial(naive_scores, ctx, depth, params.cost_per_kj),
                         min_time_s=0.0, repeats=1)
        rows.append((label, cand, base, 1.0))
    report(rows, args.json)
    cmaes = make_planner("cmaes", CMAESParams())
    cmaes.reset(0)
    plan = time_call("cmaes plan", lambda: cmaes.optimise(ctx), min_time_s=0.0, repeats=3)  # type: ignore[attr-defined]
    print(f"cmaes plan (population 200, <= 100 generations, 5 primitives): {plan.median_s * 1e3:.0f} ms "
          f"(the reference: ~77 s per plan)")


if __name__ == "__main__":
    main()
