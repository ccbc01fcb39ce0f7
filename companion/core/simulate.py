"""A simulated search over N worlds at once: the core of the environment and the benchmark.

``SearchBatch`` holds, for each of N worlds, the belief (log-odds), coverage counts, the
vehicle's lattice node, the energy left and the targets found, and flies one primitive per
world per ``step``: sensing follows ``companion.core.search`` (one frame per newly visited cell), the
readings are drawn from the ground truth with the *true* sensor and fused with the error rates
the *belief's* sensor model assumes (they differ under model mismatch), and the budget is
charged the edge's energy. N = 1 is the single environment; each world draws its readings from
its own random generator, so a batch gives exactly the transitions of N single runs with the
same seeds.

Found targets are latched: a target counts as found the first time its cell's belief reaches
``found_threshold`` (the paper's 0.95), even if later false negatives lower it again.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated, NamedTuple

import numpy as np
import numpy.typing as npt
import pydantic.dataclasses
from pydantic import Field, Strict

from companion.configs import CONFIG, Positive
from companion.core.belief import (
    LOG_ODDS_LIMIT,
    apply_readings,
    entropy_bits_from_log_odds,
    log_odds_from_prob,
)
from companion.core.search import EdgeTable, sample_cells, valid_actions
from companion.core.sensor import SensorModel
from companion.worlds import World

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# The default battery for the paper-scale setting (30 x 30 cells of 1 m, paper lattice, 5 x 5
# footprint): 40 kJ, about 180 s of flight, lets a boustrophedon lawnmower cover ~80 % of the
# area -- the paper's regime (its Table 1 coverage is 66-80 %), where the battery cannot cover
# everything and a good planner must choose where to look. Measured on seeds 100-115:
# lawnmower 81 % coverage / 76 % search efficiency, coverage planner 85 / 75, DP 86 / 85.
# (At 60 kJ, ~60 primitives, the lawnmower covers 98 % and finds 93 % of the targets: every
# planner converges on "look everywhere" and the comparison says little.)
DEFAULT_BUDGET_J = 40_000.0


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class SearchConfig:
    """Episode settings shared by the environment, the benchmark and the flight daemon's model.

    Attributes:
        budget_j: energy budget of one search (J).
        altitude_m: search altitude above ground (m); None = the sensor's reference altitude.
        found_threshold: belief at which a target cell counts as found.
    """

    budget_j: Positive = DEFAULT_BUDGET_J
    altitude_m: Positive | None = None
    found_threshold: Annotated[float, Strict(), Field(gt=0, lt=1)] = 0.95


class StepResult(NamedTuple):
    """What one step did to each of the N worlds (arrays of shape (N,)); for a world that did
    not move (action -1) every quantity is zero and its entropies are equal."""

    edge_id: IntArray
    energy_j: FloatArray
    cost: FloatArray
    entropy_before_bits: FloatArray
    entropy_after_bits: FloatArray
    footprint_prior_mass: FloatArray
    newly_found: IntArray
    n_frames: IntArray
    done: BoolArray
    footprint_open_mass: FloatArray | None = None  # the part of footprint_prior_mass in cells
    # whose belief was below found_threshold (not yet declared found)


class _Footprints(NamedTuple):
    flat: IntArray  # (N, S*K) flat cells seen, -1 padding
    mag: FloatArray  # (S*K,) |log-odds increment| the belief model assumes per reading
    u_true: FloatArray  # (S*K,) the true camera's error rate per reading


class SearchBatch:
    """N simulated searches stepped together; see the module docstring."""

    def __init__(self, worlds: Sequence[World], table: EdgeTable, sensor: SensorModel,
                 rngs: Sequence[np.random.Generator], config: SearchConfig | None = None,
                 true_sensor: SensorModel | None = None) -> None:
        if not worlds:
            raise ValueError("SearchBatch needs at least one world")
        if len(rngs) != len(worlds):
            raise ValueError(f"need one random generator per world: {len(worlds)} worlds, {len(rngs)} rngs")
        grid = worlds[0].grid
        for k, w in enumerate(worlds):
            if w.grid != grid:
                raise ValueError(f"worlds[{k}] has grid {w.grid}, worlds[0] has {grid}: one grid per batch")
        self.grid = grid
        self.table = table
        self.sensor = sensor
        self.true_sensor = true_sensor or sensor
        self.config = config or SearchConfig()
        self.worlds = tuple(worlds)
        self.rngs = list(rngs)
        n = len(worlds)
        self.target_flat = np.stack([w.target_mask.reshape(-1) for w in worlds])
        self.n_targets = np.array([w.n_targets for w in worlds], dtype=np.int64)
        self.blocked = np.stack([w.no_fly for w in worlds])
        self.prior_log_odds = np.stack([log_odds_from_prob(w.prior) for w in worlds])
        self.log_odds = self.prior_log_odds.copy()
        self.coverage = np.zeros((n, *grid.shape), dtype=np.int64)
        self.found = np.zeros((n, *grid.shape), dtype=bool)
        self.vertex = np.zeros(n, dtype=np.int64)
        self.position_ne_m = grid.center_of(np.array([w.start_cell for w in worlds], dtype=np.int64))
        self.budget_left_j = np.full(n, self.config.budget_j, dtype=np.float64)
        self.energy_used_j = np.zeros(n, dtype=np.float64)
        self.prior_mass = np.array([float(w.prior.sum()) for w in worlds])  # initial belief mass
        self.steps = np.zeros(n, dtype=np.int64)
        self._fp = self._footprint_tables()

    @property
    def n(self) -> int:
        return int(self.vertex.shape[0])

    @property
    def prob(self) -> FloatArray:
        """Current beliefs (N, H, W)."""
        return np.asarray(1.0 / (1.0 + np.exp(-self.log_odds)))

    def entropy_bits(self) -> FloatArray:
        """Total belief entropy (N,) in bits."""
        return np.asarray(entropy_bits_from_log_odds(self.log_odds).sum(axis=(1, 2)))

    def n_found(self) -> IntArray:
        return np.asarray(self.found.sum(axis=(1, 2)), dtype=np.int64)

    def valid_mask(self, extra_energy_j: npt.ArrayLike | None = None) -> BoolArray:
        """(N, A) valid actions of every world at its current node."""
        return valid_actions(self.table, self.grid, self.vertex, self.position_ne_m, self.budget_left_j,
                             self.blocked, extra_energy_j)

    def _footprint_tables(self) -> tuple[IntArray, FloatArray, FloatArray]:
        """Offsets of the true camera's footprint, its error rates and the belief's assumed ones."""
        alt = self.config.altitude_m
        true_fp = self.true_sensor.footprint(alt, self.grid.cell_m)
        if self.true_sensor is self.sensor:
            assumed = np.asarray(true_fp.error_rate, dtype=np.float64)
        else:
            assumed = self.sensor.error_rate_at(true_fp.offsets, alt, self.grid.cell_m)
        return (np.asarray(true_fp.offsets, dtype=np.int64), np.asarray(true_fp.error_rate, dtype=np.float64),
                assumed)

    def footprints(self, centres_flat: IntArray) -> _Footprints:
        """Cells seen (N, S*K) by frames centred on flat cells (N, S) (-1 = no frame)."""
        offsets, u_true, u_assumed = self._fp
        rows, cols = self.grid.shape
        ci, cj = np.divmod(np.maximum(centres_flat, 0), cols)
        cells_i = ci[..., None] + offsets[:, 0]
        cells_j = cj[..., None] + offsets[:, 1]
        ok = (centres_flat >= 0)[..., None] & (cells_i >= 0) & (cells_i < rows)
        ok &= (cells_j >= 0) & (cells_j < cols)
        flat = np.where(ok, cells_i * cols + cells_j, -1).reshape(centres_flat.shape[0], -1)
        s = centres_flat.shape[-1]
        mag = np.tile(np.log1p(-u_assumed) - np.log(u_assumed), s)
        return _Footprints(flat.astype(np.int64), mag, np.tile(u_true, s))

    def step(self, actions: npt.ArrayLike) -> StepResult:
        """Fly action a[n] (an index into the action table; -1 = stay) in every world.

        Raises ValueError naming the world and action when an action is not valid; then nothing
        changes in any world.
        """
        a = np.asarray(actions, dtype=np.int64).reshape(-1)
        if a.shape[0] != self.n:
            raise ValueError(f"need one action per world ({self.n}), got {a.shape[0]}")
        mask = self.valid_mask()
        moving = a >= 0
        bad = moving & ~mask[np.arange(self.n), np.clip(a, 0, mask.shape[1] - 1)]
        bad |= moving & (a >= mask.shape[1])
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(f"action {int(a[k])} is not valid in world {k} at vertex {int(self.vertex[k])}")
        edges = np.where(moving, self.table.action_table[self.vertex, np.clip(a, 0, None)], -1)
        centres, _ = sample_cells(self.table, self.grid, edges, self.position_ne_m)
        fp = self.footprints(centres)
        h_before = self.entropy_bits()
        prior_mass, open_mass = self._footprint_mass(fp.flat)
        delta = self._draw_readings(fp)
        apply_readings(self.log_odds, fp.flat, delta, limit=LOG_ODDS_LIMIT, inplace=True)
        valid = fp.flat >= 0
        rows = np.broadcast_to(np.arange(self.n)[:, None], fp.flat.shape)
        np.add.at(self.coverage.reshape(self.n, -1), (rows[valid], fp.flat[valid]), 1)
        newly = self._latch_found()
        safe = np.maximum(edges, 0)
        energy = np.where(moving, self.table.energy_j[safe], 0.0)
        cost = np.where(moving, np.asarray(self.table.lattice.cost, dtype=np.float64)[safe], 0.0)
        self.budget_left_j -= energy
        self.energy_used_j += energy
        step_m = np.where(moving[:, None], self.table.displacement_m[safe], 0.0)
        self.position_ne_m = self.position_ne_m + step_m
        edge_to = np.asarray(self.table.lattice.edge_to, dtype=np.int64)
        self.vertex = np.where(moving, edge_to[safe], self.vertex)
        self.steps += moving
        done = np.asarray(~self.valid_mask().any(axis=1), dtype=bool)
        return StepResult(edges, energy, cost, h_before, self.entropy_bits(), prior_mass, newly,
                          (centres >= 0).sum(axis=1), done, open_mass)

    def _footprint_mass(self, flat: IntArray) -> tuple[FloatArray, FloatArray]:
        """Current belief mass over the union of the cells each world is about to see (N,), and
        the part of it in cells still below the found threshold (N,)."""
        seen = np.zeros((self.n, self.grid.n_cells), dtype=bool)
        rows = np.broadcast_to(np.arange(self.n)[:, None], flat.shape)
        valid = flat >= 0
        seen[rows[valid], flat[valid]] = True
        log_odds = self.log_odds.reshape(self.n, -1)
        prob = self.prob.reshape(self.n, -1)
        mass = prob * seen
        open_cells = log_odds < _logit(self.config.found_threshold)
        return np.asarray(mass.sum(axis=1)), np.asarray((mass * open_cells).sum(axis=1))

    def _draw_readings(self, fp: _Footprints) -> FloatArray:
        """Log-odds increments (N, S*K): readings drawn per world from its own generator."""
        delta = np.zeros(fp.flat.shape, dtype=np.float64)
        for n in range(self.n):
            sel = np.flatnonzero(fp.flat[n] >= 0)
            if sel.size == 0:
                continue
            truth = self.target_flat[n, fp.flat[n, sel]]
            flip = self.rngs[n].random(sel.size) < fp.u_true[sel]
            z = truth ^ flip
            delta[n, sel] = np.where(z, fp.mag[sel], -fp.mag[sel])
        return delta

    def _latch_found(self) -> IntArray:
        targets = self.target_flat.reshape(self.found.shape)
        now = (self.log_odds >= _logit(self.config.found_threshold)) & targets
        newly = now & ~self.found
        self.found |= now
        return np.asarray(newly.sum(axis=(1, 2)), dtype=np.int64)


def _logit(p: float) -> float:
    return float(np.log(p) - np.log1p(-p))
