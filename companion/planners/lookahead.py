"""Vectorized lookahead over primitive sequences: what flying them would be worth, without flying.

Every model-based baseline scores a sequence of primitives by the cells its footprints would
see. A cell's worth is

    info_weight * min(H_c, sum of the expected entropy reductions of its readings)
      + seen_value_c   (once, if it is seen at all)

where ``H_c`` is the cell's current entropy in bits and the expected entropy reduction of one
reading with error rate ``u`` is ``H(p) - E_z[H(p | z)]`` at the cell's current belief ``p``.
Capping the sum at ``H_c`` keeps a cell seen by several frames from counting more than it can
possibly give (the sum of single-reading gains is an upper bound on the information of
conditionally independent readings, and so is ``H_c``). ``seen_value`` expresses the other
utilities: ``belief`` (greedy's f1 term), ``1`` for a not yet covered cell (coverage),
``belief`` of a not yet covered cell (prioritised coverage). Cells are counted once per
sequence however often it sees them -- the reference code's coverage baseline double-counted.

The lookahead keeps, for each of M sequence prefixes, a dense per-cell record of the gains
accumulated so far and of the cells already seen (M, H*W + 1; the extra last cell is where
footprint cells outside the area go, worth nothing), so that extending all M prefixes by K
actions each is one numpy gather over (M, K, C) footprint cells of the patterns
(``companion.planners.patterns``). Nothing of the planning context is modified.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from companion.core.belief import cell_entropy_bits
from companion.core.frames import GridSpec
from companion.planners.base import PlanningContext
from companion.planners.patterns import PatternBank, split_position

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


def reading_gain_bits(prob: npt.ArrayLike, error_rate: npt.ArrayLike) -> FloatArray:
    """Expected entropy reduction (bits) of one symmetric reading: ``H(p) - E_z[H(p | z)]``.

    Args:
        prob: (...) beliefs in [0, 1]; error_rate: (L,) error rates in (0, 0.5].
    Returns:
        (..., L) expected reductions, in [0, H(p)].
    """
    p = np.asarray(prob, dtype=np.float64)[..., None]
    u = np.asarray(error_rate, dtype=np.float64)
    p_one = p * (1.0 - u) + (1.0 - p) * u  # P(z = 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        post_one = np.where(p_one > 0, p * (1.0 - u) / p_one, 0.0)
        post_zero = np.where(p_one < 1, p * u / (1.0 - p_one), 0.0)
    after = p_one * cell_entropy_bits(post_one) + (1.0 - p_one) * cell_entropy_bits(post_zero)
    return np.asarray(np.maximum(cell_entropy_bits(p) - after, 0.0))


@dataclass(frozen=True, eq=False)
class CellValues:
    """What seeing each cell is worth during one decision (arrays over H*W + 1 cells, the last
    being the outside-the-area sentinel, worth zero).

    Attributes:
        info_weight: weight of the (capped) expected entropy reduction.
        entropy_bits: (H*W+1,) current entropy per cell, the cap.
        gain_bits: (H*W+1, L) expected entropy reduction of one reading per error level.
        seen_value: (H*W+1,) value of seeing the cell at least once.
    """

    info_weight: float
    entropy_bits: FloatArray
    gain_bits: FloatArray
    seen_value: FloatArray


def _ext(a: FloatArray) -> FloatArray:
    """Append the zero sentinel cell to a flat per-cell array (first axis)."""
    return np.concatenate([a, np.zeros((1, *a.shape[1:]))], axis=0)


def information_values(ctx: PlanningContext, levels: FloatArray, entropy_weight: float,
                       belief_weight: float) -> CellValues:
    """Greedy / DP / CMA-ES utility: ``entropy_weight`` x expected entropy reduction +
    ``belief_weight`` x belief of every cell seen."""
    b = np.asarray(ctx.belief, dtype=np.float64).reshape(-1)
    return CellValues(float(entropy_weight), _ext(cell_entropy_bits(b)), _ext(reading_gain_bits(b, levels)),
                      _ext(belief_weight * b))


def coverage_values(ctx: PlanningContext, levels: FloatArray, prioritised: bool) -> CellValues:
    """Coverage utility: 1 (or the current belief, ``prioritised``) per cell not yet covered."""
    new = (np.asarray(ctx.coverage).reshape(-1) == 0).astype(np.float64)
    if prioritised:
        new = new * np.asarray(ctx.belief, dtype=np.float64).reshape(-1)
    n = new.shape[0]
    return CellValues(0.0, np.zeros(n + 1), np.zeros((n + 1, levels.size)), _ext(new))


@dataclass(frozen=True, eq=False)
class Prefixes:
    """M sequence prefixes: where each one ends and what it has seen.

    Attributes:
        cell: (M, 2) end node cell; pid: (M,) pattern id of the end node (vertex, in-cell offset).
        budget_j: (M,) energy left; first: (M,) first action of the sequence (-1 for the root).
        value: (M,) accumulated (discounted) value; depth: number of primitives so far.
        gain: (M, H*W+1) accumulated expected reductions; seen: (M, H*W+1) cells seen.
    """

    cell: IntArray
    pid: IntArray
    budget_j: FloatArray
    first: IntArray
    value: FloatArray
    depth: int
    gain: FloatArray
    seen: BoolArray

    @property
    def m(self) -> int:
        return int(self.pid.shape[0])


class StepEval(NamedTuple):
    """N candidate (prefix, action) pairs: (N,) value gained (undiscounted, before cost) and
    energy, and the (N, C) cells the action sees with their expected reductions."""

    value: FloatArray
    energy_j: FloatArray
    flat: IntArray
    dgain: FloatArray


class Lookahead:
    """Validity and value of action sequences from one planning context (see module docstring)."""

    def __init__(self, bank: PatternBank, ctx: PlanningContext, values: CellValues) -> None:
        self.bank = bank
        self.grid: GridSpec = ctx.grid
        self.values = values
        rows, cols = ctx.grid.shape
        self._sentinel = rows * cols
        blocked = np.asarray(ctx.obstacles, dtype=bool).reshape(-1)
        self._blocked = np.concatenate([blocked, [False]]) if blocked.any() else None
        self._memo = bank.validity_memo(ctx.grid, blocked)
        cell, frac = split_position(ctx.grid, ctx.position_ne_m)
        self.root_cell = cell
        self.root_pid = bank.id_of(int(ctx.vertex), frac)

    def root(self, budget_j: float) -> Prefixes:
        """The empty sequence at the context's node."""
        n = self._sentinel + 1
        return Prefixes(self.root_cell[None, :].copy(), np.array([self.root_pid]),
                        np.array([float(budget_j)]), np.array([-1]), np.zeros(1), 0, np.zeros((1, n)),
                        np.zeros((1, n), dtype=bool))

    def flat(self, cell: IntArray, rel: IntArray) -> IntArray:
        """Flat cell index of cells ``cell + rel`` (broadcast, last axis 2); outside -> sentinel."""
        r = cell[..., 0] + rel[..., 0]
        c = cell[..., 1] + rel[..., 1]
        rows, cols = self.grid.shape
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        return np.where(inside, r * cols + c, self._sentinel)

    def _inside(self, cell: IntArray, box: IntArray) -> BoolArray:
        rows, cols = self.grid.shape
        return ((cell[..., 0] + box[..., 0] >= 0) & (cell[..., 1] + box[..., 1] >= 0)
                & (cell[..., 0] + box[..., 2] < rows) & (cell[..., 1] + box[..., 3] < cols))

    def valid(self, pre: Prefixes) -> BoolArray:
        """(M, A) actions valid from each prefix's end node: the rule of search.valid_actions."""
        st = self.bank.stacked()
        rows, cols = self.grid.shape
        flat_cell = pre.cell[:, 0] * cols + pre.cell[:, 1]
        mask, todo = self._memo.lookup(pre.pid, flat_cell)
        if todo.size:
            # a node cell and pattern seen for the first time: compute once per unique pair
            key = np.unique(pre.pid[todo] * (rows * cols) + flat_cell[todo])
            pid, fc = np.divmod(key, rows * cols)
            new = self._static_valid(pid, np.stack(np.divmod(fc, cols), axis=1))
            self._memo.store(pid, fc, new)
            mask, _ = self._memo.lookup(pre.pid, flat_cell)
        return np.asarray(mask & (st["energy_j"][pre.pid] <= pre.budget_j[:, None]))

    def _static_valid(self, pid: IntArray, cell: IntArray) -> BoolArray:
        """(N, A) actions inside the area and clear of blocked cells, with a clear way to brake,
        from nodes of patterns pid (N,) at cells (N, 2) (energy not checked)."""
        st = self.bank.stacked()
        c = cell[:, None, :]
        ok = self._inside(c, st["box"][pid])
        # braking edges' boxes and samples are stored relative to the start node's cell too
        brake_ok = self._inside(c[:, :, None, :], st["brake_box"][pid])
        if self._blocked is not None:
            ok &= ~self._blocked[self.flat(c[:, :, None, :], st["samples"][pid])].any(axis=-1)
            brake_cells = self.flat(c[:, :, None, None, :], st["brake_samples"][pid])
            brake_ok &= ~self._blocked[brake_cells].any(axis=-1)
        return np.asarray(ok & brake_ok.any(axis=-1))

    def evaluate(self, pre: Prefixes, m: IntArray, a: IntArray) -> StepEval:
        """Value of taking action a[n] (an index into the action table) after prefix m[n]."""
        st = self.bank.stacked()
        pid = pre.pid[m]
        flat = self.flat(pre.cell[m][:, None, :], st["reads"][pid, a])  # (N, C)
        v = self.values
        value = np.where(pre.seen[m[:, None], flat], 0.0, v.seen_value[flat]).sum(axis=-1)
        if v.info_weight != 0.0:
            dgain = np.einsum("ncl,ncl->nc", st["counts"][pid, a], v.gain_bits[flat])
            cap = v.entropy_bits[flat]
            before = pre.gain[m[:, None], flat]
            value += v.info_weight * (np.minimum(cap, before + dgain) - np.minimum(cap, before)).sum(axis=-1)
        else:
            dgain = np.zeros(flat.shape)
        return StepEval(value, st["energy_j"][pid, a], flat, dgain)

    def end_cells(self, pre: Prefixes, m: IntArray, a: IntArray) -> IntArray:
        """(N, 2) end node cells of action a[n] after prefix m[n]."""
        return pre.cell[m] + self.bank.stacked()["end_cell"][pre.pid[m], a]

    def advance(self, pre: Prefixes, ev: StepEval, m: IntArray, a: IntArray, sel: IntArray,
                gained: FloatArray) -> Prefixes:
        """New prefixes: prefix m[s] extended by a[s] for each s in ``sel`` (pairs of ``ev``),
        adding ``gained`` (len(sel),) to its value."""
        ms, as_ = m[sel], a[sel]
        gain = pre.gain[ms]
        seen = pre.seen[ms]
        rows = np.arange(sel.shape[0])[:, None]
        cells = ev.flat[sel]
        gain[rows, cells] += ev.dgain[sel]  # cells are unique per edge (the sentinel gains 0)
        seen[rows, cells] = True
        first = np.where(pre.first[ms] >= 0, pre.first[ms], as_)
        return Prefixes(self.end_cells(pre, ms, as_), self.bank.end_ids(pre.pid[ms], as_),
                        pre.budget_j[ms] - ev.energy_j[sel], first, pre.value[ms] + gained, pre.depth + 1,
                        gain, seen)
