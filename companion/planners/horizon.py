"""Receding-horizon planners: greedy (depth 1), dynamic programming (depth 2-3), online coverage
and prioritised coverage (depth 2). Each decision scores every sequence of ``depth`` valid
primitives with the lookahead utility (``companion.planners.lookahead``), executes the first
primitive of the best one and replans at the next node.

The search is exhaustive to ``exhaustive_depth`` (all valid sequences; with the paper's lattice
up to 80 x 80 of them at depth 2, scored in one numpy pass) and a beam beyond it: every first
action keeps its ``beam_per_action`` best continuations, so each first action is still judged
at the full depth. A sequence ends early only where no valid primitive follows (budget spent).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.ndimage import distance_transform_edt

from companion.planners.base import PlanningContext
from companion.planners.config import CoverageParams, DPParams, GreedyParams
from companion.planners.lookahead import CellValues, Lookahead, Prefixes, coverage_values, information_values
from companion.planners.patterns import PatternBank

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

ValuesFn = Callable[[PlanningContext, FloatArray], CellValues]
TerminalFn = Callable[[IntArray], FloatArray]


class BankHolder:
    """Keeps the pattern bank of the last context's table / footprint across decisions."""

    _bank: PatternBank | None = None

    def bank_for(self, ctx: PlanningContext) -> PatternBank:
        fp = ctx.sensor.footprint(ctx.altitude_m, ctx.grid.cell_m)
        if self._bank is None or not self._bank.matches(ctx.table, fp, ctx.grid.cell_m):
            self._bank = PatternBank(ctx.table, fp, ctx.grid.cell_m)
        return self._bank


@dataclass(frozen=True)
class HorizonSpec:
    """How far and how wide to look, and what a primitive costs (see DPParams)."""

    depth: int
    exhaustive_depth: int
    beam_per_action: int
    cost_per_kj: float
    discount: float = 1.0


def _top_per_group(group: IntArray, score: FloatArray, k: int) -> IntArray:
    """Indices of the k best scores within each group (ties: lower index first)."""
    order = np.lexsort((np.arange(score.size), -score, group))
    g = group[order]
    start = np.flatnonzero(np.concatenate([[True], g[1:] != g[:-1]]))
    rank = np.arange(g.size) - np.repeat(start, np.diff(np.concatenate([start, [g.size]])))
    return np.sort(order[rank < k])


def plan_sequences(look: Lookahead, ctx: PlanningContext, spec: HorizonSpec,
                   terminal: TerminalFn | None = None) -> FloatArray:
    """Best total utility (A,) of a sequence starting with each action (-inf where invalid).

    ``terminal`` (optional) maps the end cells (N, 2) of complete sequences to a bonus (N,).
    """
    n_actions = ctx.table.n_actions
    best = np.full(n_actions, -np.inf)
    pre: Prefixes = look.root(ctx.budget_left_j)
    for t in range(spec.depth):
        valid = np.asarray(ctx.valid, dtype=bool)[None, :] if t == 0 else look.valid(pre)
        if t > 0:
            dead = np.flatnonzero(~valid.any(axis=1))
            if dead.size:  # no valid continuation: the sequence is complete where it is
                bonus = terminal(pre.cell[dead]) if terminal else 0.0
                np.maximum.at(best, pre.first[dead], pre.value[dead] + bonus)
        m, a = np.nonzero(valid)
        if m.size == 0:
            break
        ev = look.evaluate(pre, m, a)
        step = spec.discount ** t * (ev.value - spec.cost_per_kj * ev.energy_j / 1000.0)
        total = pre.value[m] + step
        first = a if t == 0 else pre.first[m]
        if t == spec.depth - 1:
            bonus = terminal(look.end_cells(pre, m, a)) if terminal else 0.0
            np.maximum.at(best, first, total + bonus)
            break
        if t + 1 < spec.exhaustive_depth:
            sel = np.arange(m.size)
        else:
            sel = _top_per_group(first, total, spec.beam_per_action)
        pre = look.advance(pre, ev, m, a, sel, step[sel])
    return best


class HorizonPlanner(BankHolder):
    """Execute the first primitive of the best ``spec.depth``-primitive sequence; replan."""

    def __init__(self, name: str, spec: HorizonSpec, values: ValuesFn, frontier_weight: float = 0.0) -> None:
        self.name = name
        self.spec = spec
        self._values = values
        self._frontier_weight = float(frontier_weight)

    def reset(self, seed: int | None = None) -> None:
        """Deterministic: nothing to reset."""

    def scores(self, ctx: PlanningContext) -> FloatArray:
        """Best sequence utility (A,) starting with each action (-inf where invalid)."""
        bank = self.bank_for(ctx)
        look = Lookahead(bank, ctx, self._values(ctx, bank.levels))
        terminal = self._frontier(ctx) if self._frontier_weight > 0 else None
        return plan_sequences(look, ctx, self.spec, terminal)

    def choose(self, ctx: PlanningContext) -> int:
        valid = ctx.valid_actions()  # raises NoValidActionError when there is none
        s = self.scores(ctx)
        return int(valid[int(np.argmax(s[valid]))])

    def _frontier(self, ctx: PlanningContext) -> TerminalFn:
        """-weight x distance (cells) from an end cell to the nearest uncovered cell."""
        covered = np.asarray(ctx.coverage) > 0
        dist = distance_transform_edt(covered) if (~covered).any() else np.zeros(covered.shape)
        rows, cols = covered.shape
        w = self._frontier_weight

        def bonus(cells: IntArray) -> FloatArray:
            i = np.clip(cells[:, 0], 0, rows - 1)
            j = np.clip(cells[:, 1], 0, cols - 1)
            return np.asarray(-w * dist[i, j], dtype=np.float64)

        return bonus


def greedy_planner(params: GreedyParams | None = None) -> HorizonPlanner:
    """Greedy: the best single primitive by f1 x belief + f2 x expected entropy reduction - cost."""
    p = params or GreedyParams()
    return HorizonPlanner("greedy", HorizonSpec(1, 1, 1, p.cost_per_kj),
                          lambda ctx, lv: information_values(ctx, lv, p.entropy_weight, p.belief_weight))


def dp_planner(params: DPParams | None = None) -> HorizonPlanner:
    """Dynamic programming / receding horizon over ``depth`` primitives."""
    p = params or DPParams()
    spec = HorizonSpec(p.depth, p.exhaustive_depth, p.beam_per_action, p.cost_per_kj, p.discount)
    return HorizonPlanner("dp", spec, lambda ctx, lv: information_values(ctx, lv, p.entropy_weight,
                                                                         p.belief_weight))


def coverage_planner(params: CoverageParams | None = None, prioritised: bool = False) -> HorizonPlanner:
    """Online (prioritised) coverage: newly covered cells (belief mass) over ``depth`` primitives."""
    p = params or CoverageParams()
    spec = HorizonSpec(p.depth, p.exhaustive_depth, p.beam_per_action, p.cost_per_kj)
    name = "prioritised_coverage" if prioritised else "coverage"
    return HorizonPlanner(name, spec, lambda ctx, lv: coverage_values(ctx, lv, prioritised),
                          p.frontier_weight)
