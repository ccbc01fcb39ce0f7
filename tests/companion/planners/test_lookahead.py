"""The lookahead utility: expected entropy reduction, capping, and counting each cell once."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from companion.core.belief import cell_entropy_bits
from companion.core.search import EdgeTable
from companion.planners.lookahead import Lookahead, coverage_values, information_values, reading_gain_bits
from companion.planners.patterns import PatternBank
from tests.companion.planners.conftest import ContextFactory


def _direct_gain(p: float, u: float) -> float:
    """H(p) - E_z[H(p | z)] by enumerating the two readings."""
    total = 0.0
    for z in (0, 1):
        pz = p * ((1 - u) if z else u) + (1 - p) * (u if z else (1 - u))
        post = p * ((1 - u) if z else u) / pz
        total += pz * float(cell_entropy_bits(post))
    return float(cell_entropy_bits(p)) - total


def test_reading_gain_matches_enumeration_and_bounds() -> None:
    probs = np.array([0.01, 0.1, 0.3, 0.5, 0.9, 0.999])
    levels = np.array([0.01, 0.11, 0.21, 0.5])
    g = reading_gain_bits(probs, levels)
    assert g.shape == (6, 4)
    for i, p in enumerate(probs):
        for j, u in enumerate(levels):
            assert g[i, j] == pytest.approx(_direct_gain(p, u), abs=1e-12)
    assert np.all(g >= 0) and np.all(g <= cell_entropy_bits(probs)[:, None] + 1e-12)
    assert np.allclose(g[:, -1], 0.0)  # a coin-flip reading tells nothing
    assert np.all(np.diff(g[3, :3]) < 0)  # better cameras give more
    np.testing.assert_allclose(reading_gain_bits(np.array([0.0, 1.0]), levels), 0.0)


def _sequence_value(look: Lookahead, root: object, a1: int, a2: int) -> tuple[float, float, float]:
    """Values of a1, of a2 after a1, and of a2 alone, from the root."""
    zero = np.zeros(1, dtype=np.int64)
    ev1 = look.evaluate(root, zero, np.array([a1]))  # type: ignore[arg-type]
    pre = look.advance(root, ev1, zero, np.array([a1]), zero, ev1.value)  # type: ignore[arg-type]
    ev2 = look.evaluate(pre, zero, np.array([a2]))
    alone = look.evaluate(root, zero, np.array([a2]))  # type: ignore[arg-type]
    return float(ev1.value[0]), float(ev2.value[0]), float(alone.value[0])


def test_coverage_counts_each_new_cell_once(make_context: ContextFactory, table: EdgeTable) -> None:
    _, ctx = make_context(seed=3, steps=2)
    bank = PatternBank(table, ctx.sensor.footprint(None, 1.0), 1.0)
    look = Lookahead(bank, ctx, coverage_values(ctx, bank.levels, prioritised=False))
    root = look.root(ctx.budget_left_j)
    valid = np.flatnonzero(ctx.valid)
    uncovered = set(np.flatnonzero(np.asarray(ctx.coverage).reshape(-1) == 0).tolist())
    cells = {}
    for a in valid:
        ev = look.evaluate(root, np.zeros(1, dtype=np.int64), np.array([a]))
        seen = set(ev.flat[0][ev.flat[0] < ctx.grid.n_cells].tolist())
        cells[int(a)] = seen
        assert ev.value[0] == pytest.approx(len(seen & uncovered))  # newly covered cells, each once
    # a crafted pair whose footprints overlap: the pair's value is the size of the union
    a1, a2 = max(((x, y) for x in cells for y in cells if x != y),
                 key=lambda xy: len(cells[xy[0]] & cells[xy[1]] & uncovered))
    assert cells[a1] & cells[a2] & uncovered, "need an overlapping pair"
    v1, v2, alone = _sequence_value(look, root, a1, a2)
    assert v1 + v2 == pytest.approx(len((cells[a1] | cells[a2]) & uncovered))
    assert v2 < alone  # the overlap is not counted a second time


def test_information_value_is_capped_by_cell_entropy(make_context: ContextFactory, table: EdgeTable) -> None:
    _, ctx = make_context(seed=4)
    bank = PatternBank(table, ctx.sensor.footprint(None, 1.0), 1.0)
    look = Lookahead(bank, ctx, information_values(ctx, bank.levels, 1.0, 0.0))
    root = look.root(ctx.budget_left_j)
    a = int(np.flatnonzero(ctx.valid)[0])
    # flying the same cells again and again can never gain more than their entropy
    pre, total = root, 0.0
    zero = np.zeros(1, dtype=np.int64)
    ev = look.evaluate(root, zero, np.array([a]))
    cells = ev.flat[0][ev.flat[0] < ctx.grid.n_cells]
    h = cell_entropy_bits(np.asarray(ctx.belief).reshape(-1)[cells]).sum()
    for _ in range(6):
        ev = look.evaluate(pre, zero, np.array([a]))
        total += float(ev.value[0])
        pre = look.advance(pre, ev, zero, np.array([a]), zero, ev.value)
        pre = dataclasses.replace(pre, cell=root.cell, pid=root.pid)  # fly it again from the same node
    assert total <= h + 1e-9
    assert total > 0.9 * h  # six passes with a good camera learn nearly everything


def test_belief_weight_adds_the_belief_of_cells_seen(make_context: ContextFactory, table: EdgeTable) -> None:
    _, ctx = make_context(seed=5)
    bank = PatternBank(table, ctx.sensor.footprint(None, 1.0), 1.0)
    info = Lookahead(bank, ctx, information_values(ctx, bank.levels, 1.0, 0.0))
    both = Lookahead(bank, ctx, information_values(ctx, bank.levels, 1.0, 2.0))
    acts = np.flatnonzero(ctx.valid)
    m = np.zeros(acts.size, dtype=np.int64)
    ev_i = info.evaluate(info.root(ctx.budget_left_j), m, acts)
    ev_b = both.evaluate(both.root(ctx.budget_left_j), m, acts)
    belief = np.concatenate([np.asarray(ctx.belief).reshape(-1), [0.0]])
    mass = np.array([belief[np.unique(f)].sum() for f in ev_i.flat])
    np.testing.assert_allclose(ev_b.value - ev_i.value, 2.0 * mass)
