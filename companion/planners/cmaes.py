"""CMA-ES over a sequence of primitives (the paper's CMAES-IPP baseline), with the ``cma`` package.

A candidate is ``horizon`` desired displacements (north, east), in units of the lattice's
longest primitive: a continuous encoding in which nearby candidates decode to similar paths.
Decoding flies the sequence on the lattice: at each node the valid primitive whose displacement
is nearest the desired one is taken (a node with no valid primitive ends the sequence there, as
the search itself would end). Fitness is the lookahead utility of the decoded sequence (expected
entropy reduction of the cells it would see, each cell capped at its entropy, minus energy
cost), scored for the whole population in one vectorized pass.

The plan executed is the best decoded sequence of the whole run -- the reference code executed a
fresh sample from the final distribution instead. Its first ``execute_steps`` primitives are
flown before replanning (the paper's "limited online planning"); a plan is dropped early if the
vehicle is not where the plan expects it or its next primitive is not valid.
"""

from __future__ import annotations

from typing import NamedTuple

import cma
import numpy as np
import numpy.typing as npt

from companion.planners.base import PlanningContext
from companion.planners.config import CMAESParams
from companion.planners.horizon import BankHolder
from companion.planners.lookahead import Lookahead, Prefixes, information_values

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class Plan(NamedTuple):
    """A decoded sequence: actions (H,) (-1 after its end), its utility, and the (vertex,
    position (2,) m) the vehicle is expected at before each action."""

    actions: IntArray
    value: float
    nodes: list[tuple[int, FloatArray]]


class CMAESPlanner(BankHolder):
    """CMA-ES sequence optimisation; see the module docstring."""

    name = "cmaes"

    def __init__(self, params: CMAESParams | None = None) -> None:
        self.params = params or CMAESParams()
        self._rng = np.random.default_rng()
        self._queue: list[int] = []
        self._expect: list[tuple[int, FloatArray]] = []
        self.last_plan: Plan | None = None
        self.generations_run = 0

    def reset(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)
        self._queue, self._expect = [], []
        self.last_plan = None

    def choose(self, ctx: PlanningContext) -> int:
        ctx.valid_actions()  # raises NoValidActionError when there is none
        if self._queue and self._on_plan(ctx):
            self._expect.pop(0)
            return self._queue.pop(0)
        plan = self.optimise(ctx)
        self.last_plan = plan
        n = int(np.sum(plan.actions >= 0))
        steps = min(self.params.execute_steps, n)
        self._queue = [int(a) for a in plan.actions[1:steps]]
        self._expect = plan.nodes[1:steps]
        return int(plan.actions[0])

    def _on_plan(self, ctx: PlanningContext) -> bool:
        vertex, pos = self._expect[0]
        ok = (vertex == ctx.vertex and np.allclose(pos, ctx.position_ne_m, atol=1e-6)
              and bool(ctx.valid[self._queue[0]]))
        if not ok:
            self._queue, self._expect = [], []
        return ok

    def optimise(self, ctx: PlanningContext) -> Plan:
        """Run CMA-ES from the context's node and return the best plan evaluated."""
        p = self.params
        bank = self.bank_for(ctx)
        look = Lookahead(bank, ctx, information_values(ctx, bank.levels, p.entropy_weight, p.belief_weight))
        disp = np.asarray(ctx.table.displacement_m)
        scale = float(np.max(np.linalg.norm(disp, axis=1)))
        seed = int(self._rng.integers(1, 2**31 - 1))  # cma treats seed 0 as "unseeded"
        es = cma.CMAEvolutionStrategy(np.zeros(2 * p.horizon), p.sigma0,
                                      {"popsize": p.population, "seed": seed, "verbose": -9,
                                       "maxiter": p.max_generations, "tolfun": 0, "tolx": 0})
        best: tuple[float, IntArray] = (-np.inf, np.zeros(0, dtype=np.int64))
        stall = 0
        self.generations_run = 0
        for _ in range(p.max_generations):
            x = np.asarray(es.ask(), dtype=np.float64)
            values, seqs = self.decode(look, ctx, x.reshape(x.shape[0], p.horizon, 2) * scale)
            es.tell(list(x), list(-values))
            self.generations_run += 1
            i = int(np.argmax(values))
            if values[i] > best[0] + 1e-9:
                best, stall = (float(values[i]), seqs[i].copy()), 0
            else:
                stall += 1
                if stall >= p.tol_generations:
                    break
        return Plan(best[1], best[0], _nodes(ctx, best[1]))

    def decode(self, look: Lookahead, ctx: PlanningContext,
               desired_m: FloatArray) -> tuple[FloatArray, IntArray]:
        """Utilities (P,) and action sequences (P, H) (-1 padded) of P candidates given as
        desired displacements (P, H, 2) m."""
        p = self.params
        n_pop, horizon = desired_m.shape[:2]
        root = look.root(ctx.budget_left_j)
        idx = np.zeros(n_pop, dtype=np.int64)
        pre = Prefixes(root.cell[idx], root.pid[idx], root.budget_j[idx], root.first[idx], root.value[idx], 0,
                       root.gain[idx], root.seen[idx])
        members = np.arange(n_pop)  # population member of each prefix row
        values = np.zeros(n_pop)
        seqs = np.full((n_pop, horizon), -1, dtype=np.int64)
        for t in range(horizon):
            disp = look.bank.stacked()["displacement_m"]  # re-fetched: advancing may add patterns
            if t == 0:
                valid = np.broadcast_to(np.asarray(ctx.valid, dtype=bool), (pre.m, ctx.table.n_actions))
            else:
                valid = look.valid(pre)
            dist = np.linalg.norm(disp[pre.pid] - desired_m[members, t][:, None, :], axis=-1)
            a = np.argmin(np.where(valid, dist, np.inf), axis=1)
            alive = np.flatnonzero(valid.any(axis=1))
            if alive.size == 0:
                break
            ev = look.evaluate(pre, alive, a[alive])
            step = ev.value - p.cost_per_kj * ev.energy_j / 1000.0
            values[members[alive]] += step
            seqs[members[alive], t] = a[alive]
            if t + 1 < horizon:
                pre = look.advance(pre, ev, alive, a[alive], np.arange(alive.size), step)
                members = members[alive]
        return values, seqs


def _nodes(ctx: PlanningContext, actions: IntArray) -> list[tuple[int, FloatArray]]:
    """(vertex, position) before each action of a plan, from the context's node."""
    table = ctx.table
    vertex, pos = int(ctx.vertex), np.asarray(ctx.position_ne_m, dtype=np.float64).copy()
    out = []
    for a in actions:
        if a < 0:
            break
        out.append((vertex, pos.copy()))
        e = int(table.action_table[vertex, a])
        pos = pos + table.displacement_m[e]
        vertex = int(table.lattice.edge_to[e])
    return out
