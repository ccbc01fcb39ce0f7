"""The engine under both environments: N episodes on one ``companion.core.simulate.SearchBatch``.

``SearchEnv`` is this engine with N = 1; ``BatchedSearchEnv`` runs N rows and replaces a finished
row's world in place, so single and batched environments share every line that decides a
transition (world draw, seeding, invalid-action rule, reward, observation, info).

Seeding (per row, so a batch row is exactly a single environment): each row has a numpy
Generator (``gymnasium.utils.seeding.np_random(seed)``, as ``gymnasium.Env.reset`` makes it).
Each episode draws from it, in order, the world seed (generated worlds only) and the seed of
the generator that draws the camera's readings. A world list is cycled with a cursor: a seeded
reset puts it at ``seed``, the first unseeded one at the row's offset, every later episode moves
it on by the stride (modulo the list's length).

Speed (``FastSearchBatch``, the SearchBatch both environments step; its transitions are
exactly SearchBatch's, bit for bit, tests/policies/test_fast_batch.py):

* valid-action masks: the mask is a pure function of the vehicles' nodes, budgets and blocked
  cells, and ``SearchBatch.step`` asks for it before and after every step: the last one is kept,
  keyed by that state, so a step computes it once; its geometric part
  (``companion.core.search.clear_actions``) is memoised per (vertex, position) in a ``ClearMemo``
  shared by every episode of an environment, for the worlds without blocked cells, so only the
  energy test is computed per step;
* entropy and belief: per-cell entropies and beliefs are kept and updated only in the cells the
  step's readings touched, instead of over every map twice per step;
* footprints: looked up per centre cell, of the frame centres packed to the left of each row
  (an edge has up to 97 sensing samples but a few distinct centres), so every per-reading array
  of a step is a few frames wide instead of 97;
* readings: drawn from each row's own generator (one call per row, as SearchBatch does) and
  fused with one vectorized pass over all rows.

Worlds: a ``WorldSource`` generates one per episode from the seed it draws, or takes it from a
``companion.worlds.world.WorldPool`` by that seed (a fifth of a batched step went into generating
worlds), or cycles through a list.
"""

from __future__ import annotations

import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.core.belief import entropy_bits_from_log_odds
from companion.core.frames import GridSpec
from companion.core.metrics import coverage_pct
from companion.core.observation import build_observation
from companion.core.search import EdgeTable, affordable_actions, clear_actions, valid_actions
from companion.core.sensor import SensorModel
from companion.core.simulate import SearchBatch, SearchConfig, StepResult, _Footprints
from companion.worlds import World, WorldConfig, WorldPool, generate_world
from policies.env_config import EnvConfig
from policies.reward import RewardTerms, compute_reward

BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

# SearchBatch attributes that hold one row per world (copied when a row's world is replaced).
PER_WORLD_STATE = ("target_flat", "n_targets", "blocked", "prior_log_odds", "log_odds", "coverage", "found",
                   "vertex", "position_ne_m", "budget_left_j", "energy_used_j", "prior_mass", "steps")
_WORLD_SEED_HIGH = 2**31 - 1
_RNG_SEED_HIGH = 2**63 - 1


class ClearMemo:
    """Memo of ``companion.core.search.clear_actions`` over one edge table and grid, for worlds without
    blocked cells: (vertex, position) -> (A,) bool. At most ``max_entries`` entries (then it
    starts again): a search visits few distinct nodes, the paper's lattice ~20 vertices per cell."""

    def __init__(self, table: EdgeTable, grid: GridSpec, max_entries: int = 200_000) -> None:
        self.table, self.grid, self.max_entries = table, grid, max_entries
        self._memo: dict[bytes, BoolArray] = {}
        self._free = np.zeros(grid.shape, dtype=bool)

    def __len__(self) -> int:
        return len(self._memo)

    def clear_rows(self, vertex: IntArray, position_ne_m: FloatArray) -> BoolArray:
        """(k, A) clear_actions of k nodes in worlds without blocked cells."""
        key = np.empty((vertex.shape[0], 3), dtype=np.float64)
        key[:, 0], key[:, 1:] = vertex, position_ne_m
        keys = typing.cast(list[bytes], key.view(np.dtype((np.void, 24))).ravel().tolist())
        memo = self._memo
        found: list[BoolArray | None] = [memo.get(k) for k in keys]
        missing = [i for i, f in enumerate(found) if f is None]
        if missing:
            if len(memo) + len(missing) > self.max_entries:
                memo.clear()
            fresh = clear_actions(self.table, self.grid, vertex[missing], position_ne_m[missing], self._free)
            for row, i in enumerate(missing):
                found[i] = memo[keys[i]] = fresh[row]
        if not found:
            return np.zeros((0, self.table.n_actions), dtype=bool)
        return np.stack(found)  # type: ignore[arg-type]


class FastSearchBatch(SearchBatch):
    """SearchBatch with cached masks, incremental entropy and belief, vectorized readings (module
    docstring); transitions identical to SearchBatch's.

    The caches rely on SearchBatch.step's order: ``_draw_readings`` is called once per step, just
    before that step's readings are fused into ``log_odds`` at exactly the cells it was given;
    every other write of per-world state goes through ``replace_worlds`` (which calls
    ``rows_replaced``)."""

    def __init__(self, worlds: Sequence[World], table: EdgeTable, sensor: SensorModel,
                 rngs: Sequence[np.random.Generator], config: SearchConfig | None = None,
                 true_sensor: SensorModel | None = None, memo: ClearMemo | None = None) -> None:
        super().__init__(worlds, table, sensor, rngs, config, true_sensor)
        self.memo = memo if memo is not None and memo.table is table and memo.grid == self.grid \
            else ClearMemo(table, self.grid)
        self._mask_key: bytes | None = None
        self._mask: BoolArray | None = None
        self._pending: IntArray | None = None
        self._has_blocked: BoolArray = np.asarray(self.blocked.reshape(self.n, -1).any(axis=1))
        self._h_cell = entropy_bits_from_log_odds(self.log_odds)
        self._prob = 1.0 / (1.0 + np.exp(-self.log_odds))
        self._fp_cells = self._footprint_cells()
        self._fp_rates: dict[int, tuple[FloatArray, FloatArray]] = {}

    # --- footprints ------------------------------------------------------------------------
    def _footprint_cells(self) -> IntArray:
        """(H*W + 1, K) flat cells of the footprint centred on each flat cell (-1 off the grid); the
        last row (index -1) is all -1, for "no frame"."""
        centres = np.append(np.arange(self.grid.n_cells, dtype=np.int64), -1)[None, :]
        flat = super().footprints(centres).flat
        return np.ascontiguousarray(flat.reshape(centres.shape[1], -1))

    def footprints(self, centres_flat: IntArray) -> _Footprints:
        """SearchBatch.footprints, looked up in a per-cell table instead of computed, of the frame
        centres packed to the left of each row first: an edge has up to S = 97 sensing samples
        but only a few distinct centre cells, and every array of the step is S * K wide. The
        readings keep their order (and their error rates, by footprint cell), so the step's
        draws, sums and results are SearchBatch's."""
        valid = centres_flat >= 0
        width = max(int(valid.sum(axis=1).max(initial=0)), 1)
        order = np.argsort(~valid, axis=1, kind="stable")[:, :width]
        centres_flat = np.take_along_axis(centres_flat, order, axis=1)
        n, s = centres_flat.shape
        if s not in self._fp_rates:
            fp = super().footprints(np.full((1, s), -1, dtype=np.int64))
            self._fp_rates[s] = (fp.mag, fp.u_true)
        mag, u_true = self._fp_rates[s]
        return _Footprints(self._fp_cells[centres_flat].reshape(n, -1), mag, u_true)

    # --- masks -----------------------------------------------------------------------------
    def _state_key(self) -> bytes:
        return self.vertex.tobytes() + self.position_ne_m.tobytes() + self.budget_left_j.tobytes()

    def valid_mask(self, extra_energy_j: npt.ArrayLike | None = None) -> BoolArray:
        if extra_energy_j is not None:
            return super().valid_mask(extra_energy_j)
        key = self._state_key()
        if self._mask is None or key != self._mask_key:
            self._mask = self._compute_mask()
            self._mask.flags.writeable = False
            self._mask_key = key
        return self._mask

    def _compute_mask(self) -> BoolArray:
        clear = np.empty((self.n, self.table.n_actions), dtype=bool)
        free = np.flatnonzero(~self._has_blocked)
        blocked = np.flatnonzero(self._has_blocked)
        if free.size:
            clear[free] = self.memo.clear_rows(self.vertex[free], self.position_ne_m[free])
        if blocked.size:
            clear[blocked] = clear_actions(self.table, self.grid, self.vertex[blocked],
                                           self.position_ne_m[blocked], self.blocked[blocked])
        return clear & affordable_actions(self.table, self.vertex, self.budget_left_j)

    # --- belief and entropy ----------------------------------------------------------------
    def _refresh(self) -> None:
        """Bring the per-cell entropy and belief up to date in the cells the last readings touched."""
        if self._pending is None:
            return
        flat = self._pending
        self._pending = None
        valid = flat >= 0
        rows = np.broadcast_to(np.arange(self.n)[:, None], flat.shape)[valid]
        g = rows * self.grid.n_cells + flat[valid]
        lo = self.log_odds.reshape(-1)[g]
        self._h_cell.reshape(-1)[g] = entropy_bits_from_log_odds(lo)
        self._prob.reshape(-1)[g] = 1.0 / (1.0 + np.exp(-lo))

    @property
    def prob(self) -> FloatArray:
        """Current beliefs (N, H, W), a new array (as SearchBatch's: it does not change with later
        steps), copied from the cache."""
        self._refresh()
        return self._prob.copy()

    def entropy_bits(self) -> FloatArray:
        self._refresh()
        return np.asarray(self._h_cell.sum(axis=(1, 2)))

    def _draw_readings(self, fp: _Footprints) -> FloatArray:
        """SearchBatch._draw_readings (the same draws from the same generators), fused in one pass;
        records the cells about to change."""
        self._refresh()
        valid = fp.flat >= 0
        counts = valid.sum(axis=1).tolist()
        delta = np.zeros(fp.flat.shape, dtype=np.float64)
        if any(counts):
            draws = np.concatenate([self.rngs[n].random(c) for n, c in enumerate(counts) if c])
            rows = np.broadcast_to(np.arange(self.n)[:, None], fp.flat.shape)[valid]
            cols = np.broadcast_to(np.arange(fp.flat.shape[1]), fp.flat.shape)[valid]
            truth = self.target_flat[rows, fp.flat[valid]]
            z = truth ^ (draws < fp.u_true[cols])
            mag = fp.mag[cols]
            delta[valid] = np.where(z, mag, -mag)
        self._pending = fp.flat
        return delta

    def rows_replaced(self, rows: IntArray, row_mask: BoolArray) -> None:
        """Per-world state of ``rows`` was replaced (new episodes, ``replace_worlds``): rebuild their
        caches; ``row_mask`` (k, A) is their valid-action mask, already computed."""
        self._refresh()
        self._has_blocked[rows] = np.asarray(self.blocked[rows]).reshape(len(rows), -1).any(axis=1)
        self._h_cell[rows] = entropy_bits_from_log_odds(self.log_odds[rows])
        self._prob[rows] = 1.0 / (1.0 + np.exp(-self.log_odds[rows]))
        if self._mask is None:
            return
        mask = self._mask.copy()
        mask[rows] = row_mask
        mask.flags.writeable = False
        self._mask, self._mask_key = mask, self._state_key()


def replace_worlds(batch: SearchBatch, rows: IntArray, worlds: Sequence[World],
                   rngs: Sequence[np.random.Generator]) -> None:
    """Start fresh searches in ``rows`` of ``batch`` (same state a new SearchBatch would have)."""
    fresh = SearchBatch(worlds, batch.table, batch.sensor, rngs, batch.config, batch.true_sensor)
    if fresh.grid != batch.grid:
        raise ValueError(f"world grid {fresh.grid} differs from the batch's {batch.grid}: one grid per batch")
    unknown = [k for k, v in vars(fresh).items() if isinstance(v, np.ndarray) and k not in PER_WORLD_STATE
               and v.shape[:1] == (len(rows),)]
    if unknown:
        raise RuntimeError(f"SearchBatch has per-world state {unknown} not in PER_WORLD_STATE: update it")
    for name in PER_WORLD_STATE:
        getattr(batch, name)[rows] = getattr(fresh, name)
    all_worlds = list(batch.worlds)
    for k, r in enumerate(rows):
        all_worlds[int(r)] = worlds[k]
        batch.rngs[int(r)] = rngs[k]
    batch.worlds = tuple(all_worlds)


def start_masks(table: EdgeTable, worlds: Sequence[World], config: EnvConfig,
                memo: ClearMemo | None = None) -> BoolArray:
    """(k, A) valid first actions of searches in k worlds of one grid (hovering at the start cell
    with the full budget); ValueError naming the world if one has none. ``memo`` (of this table
    and grid) answers for the worlds without blocked cells."""
    mask = _first_actions(table, worlds, config, memo)
    for k in np.flatnonzero(~mask.any(axis=1)):
        w = worlds[int(k)]
        raise ValueError(f"world (seed {w.seed}) offers no valid primitive at its start cell "
                         f"{w.start_cell} with a budget of {config.search.budget_j} J: raise the "
                         "budget or move the no-fly zones")
    return mask


def offers_a_start(table: EdgeTable, world: World, config: EnvConfig, memo: ClearMemo | None = None) -> bool:
    """Whether a search in ``world`` has a valid first primitive (``start_masks`` without the error)."""
    return bool(_first_actions(table, [world], config, memo).any())


def _first_actions(table: EdgeTable, worlds: Sequence[World], config: EnvConfig,
                   memo: ClearMemo | None) -> BoolArray:
    """(k, A) valid first actions (``start_masks``), possibly with rows of none."""
    grid = worlds[0].grid
    starts = grid.center_of(np.array([w.start_cell for w in worlds], dtype=np.int64))
    budget = np.full(len(worlds), config.search.budget_j)
    vertex = np.zeros(len(worlds), dtype=np.int64)
    blocked = np.stack([w.no_fly for w in worlds])
    if memo is None or memo.table is not table or memo.grid != grid:
        mask = valid_actions(table, grid, vertex, starts, budget, blocked)
    else:
        clear = np.empty((len(worlds), table.n_actions), dtype=bool)
        has = blocked.reshape(len(worlds), -1).any(axis=1)
        free, blk = np.flatnonzero(~has), np.flatnonzero(has)
        if free.size:
            clear[free] = memo.clear_rows(vertex[free], starts[free])
        if blk.size:
            clear[blk] = clear_actions(table, grid, vertex[blk], starts[blk], blocked[blk])
        mask = clear & affordable_actions(table, vertex, budget)
    return mask


REDRAWS = 100  # WorldSource.draw: generated worlds tried per episode before giving up


@dataclass(frozen=True)
class WorldSource:
    """Where episodes' worlds come from: generated under ``config`` (taken from ``pool`` by their
    seed when one is given: ``WorldPool.pick``), or cycled through ``worlds``."""

    config: WorldConfig
    worlds: tuple[World, ...] = ()
    pool: WorldPool | None = None

    def __post_init__(self) -> None:
        if self.pool is not None and self.pool.config != self.config:
            raise ValueError("the world pool was generated under another world config than the "
                             "environment's: generate it with the environment's config.world")

    def draw(self, rng: np.random.Generator, cursor: int,
             playable: Callable[[World], bool] | None = None) -> tuple[World, np.random.Generator]:
        """The world of the next episode and the generator of its camera readings. A generated
        world that is not ``playable`` (its start cell offers no valid first primitive: boxed in by
        no-fly zones and the border, say) is drawn again, up to ``REDRAWS`` times, after which
        the last one is returned and ``start_masks`` names it; given worlds are never replaced."""
        if self.worlds:
            world = self.worlds[cursor % len(self.worlds)]
        else:
            for _ in range(REDRAWS):
                seed = int(rng.integers(0, _WORLD_SEED_HIGH))
                world = self.pool.pick(seed) if self.pool is not None else generate_world(seed, self.config)
                if playable is None or playable(world):
                    break
        return world, np.random.default_rng(int(rng.integers(0, _RNG_SEED_HIGH)))


class SearchRows:
    """N episodes of one environment config on one SearchBatch (module docstring)."""

    def __init__(self, config: EnvConfig, table: EdgeTable, source: WorldSource, first: Sequence[World],
                 rngs: Sequence[np.random.Generator], memo: ClearMemo | None = None) -> None:
        self.config = config
        self.table = table
        self.source = source
        self.sensor = SensorModel(config.sensor)
        self.true_sensor = None if config.true_sensor is None else SensorModel(config.true_sensor)
        self.n_vertices = table.lattice.n_vertices
        start_masks(table, first, config, memo)
        self.batch = FastSearchBatch(first, table, self.sensor, rngs, config.search, self.true_sensor, memo)
        n = self.batch.n
        self.previous_action = np.full(n, -1, dtype=np.int64)
        self.env_steps = np.zeros(n, dtype=np.int64)
        self.prior = np.stack([w.prior for w in first])
        self.h_init = self.batch.entropy_bits()
        self.h_now = self.h_init.copy()
        self.last_terms: RewardTerms | None = None
        self.last_invalid = np.zeros(n, dtype=bool)
        self.last_energy_j = np.zeros(n)

    @property
    def n(self) -> int:
        return self.batch.n

    def restart(self, rows: IntArray, worlds: Sequence[World], rngs: Sequence[np.random.Generator]) -> None:
        """New episodes in ``rows``; ValueError (nothing changed) if a world offers no valid first action."""
        first_mask = start_masks(self.table, worlds, self.config, self.batch.memo)
        replace_worlds(self.batch, rows, worlds, rngs)
        self.batch.rows_replaced(rows, first_mask)
        self.previous_action[rows] = -1
        self.env_steps[rows] = 0
        self.prior[rows] = np.stack([w.prior for w in worlds])
        self.h_init[rows] = self.batch.entropy_bits()[rows]
        self.h_now[rows] = self.h_init[rows]
        self.last_invalid[rows] = False
        self.last_energy_j[rows] = 0.0
        if self.last_terms is not None:  # fresh arrays: step() returned the old ones to the caller
            terms = [t.copy() for t in self.last_terms]
            for t in terms:
                t[rows] = 0.0
            self.last_terms = RewardTerms(*terms)

    def mask(self) -> BoolArray:
        return self.batch.valid_mask()

    def step(self, actions: npt.ArrayLike) -> tuple[FloatArray, BoolArray, BoolArray]:
        """Fly one action per row; returns (reward, terminated, truncated), each (N,).

        An invalid action (not a valid index at the row's node) raises ValueError naming the
        row under ``invalid_action: raise`` (nothing changes), or flies nothing and is charged
        ``reward.invalid_action_penalty`` under ``noop``.
        """
        a = np.asarray(actions)
        if a.shape != (self.n,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions must be {self.n} integers (one per world), got {a.dtype} {a.shape}")
        a = a.astype(np.int64)
        mask = self.mask()
        if not mask.any(axis=1).all():
            row = int(np.flatnonzero(~mask.any(axis=1))[0])
            raise RuntimeError(f"world {row} has no valid action left (its episode is over): reset it first")
        in_range = (a >= 0) & (a < mask.shape[1])
        invalid = ~in_range | ~mask[np.arange(self.n), np.clip(a, 0, mask.shape[1] - 1)]
        if invalid.any() and self.config.invalid_action == "raise":
            k = int(np.flatnonzero(invalid)[0])
            raise ValueError(f"action {int(a[k])} is not valid in world {k} at vertex "
                             f"{int(self.batch.vertex[k])} (see info['action_mask'])")
        result = self.batch.step(np.where(invalid, -1, a))
        terms = self._reward(result, invalid)
        self.previous_action = np.where(invalid, self.previous_action, a)
        self.env_steps += 1
        terminated = np.asarray(result.done, dtype=bool).copy()
        limit = self.config.max_steps
        truncated = np.zeros(self.n, dtype=bool)
        if limit is not None:
            truncated = ~terminated & (self.env_steps >= limit)
        self.last_terms, self.last_invalid = terms, invalid
        self.last_energy_j = np.where(invalid, 0.0, np.asarray(result.energy_j, dtype=np.float64))
        self.h_now = np.asarray(result.entropy_after_bits, dtype=np.float64).copy()
        return terms.total, terminated, truncated

    def _reward(self, result: StepResult, invalid: BoolArray) -> RewardTerms:
        return compute_reward(self.config.reward, result, self.batch.grid.n_cells, self.batch.prior_mass,
                              self.batch.n_targets, invalid)

    def observe(self, rows: IntArray | None = None, prob: FloatArray | None = None) -> dict[str, np.ndarray]:
        """Batched observation of all rows (or of ``rows``); ``prob`` = ``batch.prob`` if known."""
        b = self.batch
        sel: Any = slice(None) if rows is None else rows
        belief = (b.prob if prob is None else prob)[sel]
        return build_observation(self.config.observation, b.grid, belief, b.blocked[sel],
                                 b.coverage[sel], b.position_ne_m[sel], b.vertex[sel],
                                 self.previous_action[sel], self.mask()[sel], self.n_vertices,
                                 search_left_j=b.budget_left_j[sel])

    def info(self, prob: FloatArray | None = None, rows: IntArray | None = None) -> dict[str, np.ndarray]:
        """Per-row info arrays (N, ...) of all rows (or (k, ...) of ``rows``): see policies.env for
        the keys; ``prob`` = ``batch.prob`` (all rows) if known."""
        b = self.batch
        prob = b.prob if prob is None else prob
        sel: Any = slice(None) if rows is None else rows
        found = np.asarray(b.found[sel].sum(axis=(1, 2)), dtype=np.int64)
        terms = self.last_terms
        zero = np.zeros(found.shape[0])
        worlds = b.worlds if rows is None else [b.worlds[int(r)] for r in rows]
        return {
            "action_mask": self.mask()[sel].copy(),
            "found": found,
            "n_targets": b.n_targets[sel].copy(),
            "search_efficiency_pct": 100.0 * found / b.n_targets[sel],
            "coverage_pct": np.asarray(coverage_pct(self.prior[sel], prob[sel])),
            "entropy_reduction_pct": 100.0 * (1.0 - self.h_now[sel] / self.h_init[sel]),
            "budget_left_j": b.budget_left_j[sel].copy(),
            "energy_used_j": b.energy_used_j[sel].copy(),
            "step_energy_j": self.last_energy_j[sel].copy(),
            "steps": self.env_steps[sel].copy(),
            "world_seed": np.array([w.seed for w in worlds], dtype=np.int64),
            "invalid_action": self.last_invalid[sel].copy(),
            "reward_entropy": zero if terms is None else terms.entropy[sel].copy(),
            "reward_coverage": zero if terms is None else terms.coverage[sel].copy(),
            "reward_cost": zero if terms is None else terms.cost[sel].copy(),
            "reward_target": zero if terms is None else terms.target[sel].copy(),
        }


def row_info(info: dict[str, np.ndarray], row: int) -> dict[str, Any]:
    """One row of ``SearchRows.info`` as a single environment's info (Python scalars, mask (A,))."""
    return {k: (v[row].copy() if v.ndim > 1 else v[row].item()) for k, v in info.items()}
