"""The engine under both environments: N episodes on one ``companion.simulate.SearchBatch``.

``SearchEnv`` is this engine with N = 1; ``BatchedSearchEnv`` runs N rows and replaces a finished
row's world in place, so single and batched environments share every line that decides a
transition (world draw, seeding, invalid-action rule, reward, observation, info).

Seeding (per row, so a batch row is exactly a single environment): each row has a numpy
Generator (``gymnasium.utils.seeding.np_random(seed)``, as ``gymnasium.Env.reset`` makes it).
Each episode draws from it, in order, the world seed (generated worlds only) and the seed of
the generator that draws the camera's readings. A world list is cycled with a cursor: a seeded
reset puts it at ``seed``, the first unseeded one at the row's offset, every later episode moves
it on by the stride (modulo the list's length).

Valid-action masks: the mask is a pure function of the vehicles' nodes and budgets, and
``SearchBatch.step`` computes it before and after every step; ``_CachedMaskBatch`` keeps the
last one keyed by that state so that one step computes it once instead of three times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from companion.belief import entropy_bits_from_log_odds
from companion.metrics import coverage_pct
from companion.observation import build_observation
from companion.search import EdgeTable, valid_actions
from companion.sensor import SensorModel
from companion.simulate import SearchBatch, StepResult
from companion.worlds import World, WorldConfig, generate_world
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


class _CachedMaskBatch(SearchBatch):
    """SearchBatch whose plain ``valid_mask()`` is cached against (vertex, position, budget)."""

    _mask_key: bytes | None = None
    _mask: BoolArray | None = None

    def _state_key(self) -> bytes:
        return self.vertex.tobytes() + self.position_ne_m.tobytes() + self.budget_left_j.tobytes()

    def valid_mask(self, extra_energy_j: npt.ArrayLike | None = None) -> BoolArray:
        if extra_energy_j is not None:
            return super().valid_mask(extra_energy_j)
        key = self._state_key()
        if self._mask is None or key != self._mask_key:
            self._mask = super().valid_mask()
            self._mask.flags.writeable = False
            self._mask_key = key
        return self._mask

    def set_rows_mask(self, rows: IntArray, row_mask: BoolArray) -> None:
        """Store the masks (k, A) of ``rows`` just restarted (computed by ``start_masks``), so that
        only the new worlds' masks are computed after a partial reset."""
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
               and v.shape[:1] == (len(rows),) and k != "_mask"]
    if unknown:
        raise RuntimeError(f"SearchBatch has per-world state {unknown} not in PER_WORLD_STATE: update it")
    for name in PER_WORLD_STATE:
        getattr(batch, name)[rows] = getattr(fresh, name)
    all_worlds = list(batch.worlds)
    for k, r in enumerate(rows):
        all_worlds[int(r)] = worlds[k]
        batch.rngs[int(r)] = rngs[k]
    batch.worlds = tuple(all_worlds)


def start_masks(table: EdgeTable, worlds: Sequence[World], config: EnvConfig) -> BoolArray:
    """(k, A) valid first actions of searches in k worlds of one grid (hovering at the start cell
    with the full budget); ValueError naming the world if one has none."""
    grid = worlds[0].grid
    starts = grid.center_of(np.array([w.start_cell for w in worlds], dtype=np.int64))
    budget = np.full(len(worlds), config.search.budget_j)
    mask = valid_actions(table, grid, np.zeros(len(worlds), dtype=np.int64), starts, budget,
                         np.stack([w.no_fly for w in worlds]))
    for k in np.flatnonzero(~mask.any(axis=1)):
        w = worlds[int(k)]
        raise ValueError(f"world (seed {w.seed}) offers no valid primitive at its start cell "
                         f"{w.start_cell} with a budget of {config.search.budget_j} J: raise the "
                         "budget or move the no-fly zones")
    return mask


@dataclass(frozen=True)
class WorldSource:
    """Where episodes' worlds come from: generated under ``config``, or cycled through ``worlds``."""

    config: WorldConfig
    worlds: tuple[World, ...] = ()

    def draw(self, rng: np.random.Generator, cursor: int) -> tuple[World, np.random.Generator]:
        """The world of the next episode and the generator of its camera readings."""
        if self.worlds:
            world = self.worlds[cursor % len(self.worlds)]
        else:
            world = generate_world(int(rng.integers(0, _WORLD_SEED_HIGH)), self.config)
        return world, np.random.default_rng(int(rng.integers(0, _RNG_SEED_HIGH)))


class SearchRows:
    """N episodes of one environment config on one SearchBatch (module docstring)."""

    def __init__(self, config: EnvConfig, table: EdgeTable, source: WorldSource, first: Sequence[World],
                 rngs: Sequence[np.random.Generator]) -> None:
        self.config = config
        self.table = table
        self.source = source
        self.sensor = SensorModel(config.sensor)
        self.true_sensor = None if config.true_sensor is None else SensorModel(config.true_sensor)
        self.n_vertices = table.lattice.n_vertices
        start_masks(table, first, config)
        self.batch = _CachedMaskBatch(first, table, self.sensor, rngs, config.search, self.true_sensor)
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
        first_mask = start_masks(self.table, worlds, self.config)
        replace_worlds(self.batch, rows, worlds, rngs)
        self.batch.set_rows_mask(rows, first_mask)
        self.previous_action[rows] = -1
        self.env_steps[rows] = 0
        self.prior[rows] = np.stack([w.prior for w in worlds])
        self.h_init[rows] = entropy_bits_from_log_odds(self.batch.log_odds[rows]).sum(axis=(1, 2))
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

    def info(self, prob: FloatArray | None = None) -> dict[str, np.ndarray]:
        """Per-row info arrays (N, ...): see policies.env for the keys; ``prob`` = ``batch.prob``."""
        b = self.batch
        prob = b.prob if prob is None else prob
        found = b.n_found()
        terms = self.last_terms
        zero = np.zeros(self.n)
        return {
            "action_mask": self.mask().copy(),
            "found": found,
            "n_targets": b.n_targets.copy(),
            "search_efficiency_pct": 100.0 * found / b.n_targets,
            "coverage_pct": np.asarray(coverage_pct(self.prior, prob)),
            "entropy_reduction_pct": 100.0 * (1.0 - self.h_now / self.h_init),
            "budget_left_j": b.budget_left_j.copy(),
            "energy_used_j": b.energy_used_j.copy(),
            "step_energy_j": self.last_energy_j.copy(),
            "steps": self.env_steps.copy(),
            "world_seed": np.array([w.seed for w in b.worlds], dtype=np.int64),
            "invalid_action": self.last_invalid.copy(),
            "reward_entropy": zero if terms is None else terms.entropy.copy(),
            "reward_coverage": zero if terms is None else terms.coverage.copy(),
            "reward_cost": zero if terms is None else terms.cost.copy(),
            "reward_target": zero if terms is None else terms.target.copy(),
        }


def row_info(info: dict[str, np.ndarray], row: int) -> dict[str, Any]:
    """One row of ``SearchRows.info`` as a single environment's info (Python scalars, mask (A,))."""
    return {k: (v[row].copy() if v.ndim > 1 else v[row].item()) for k, v in info.items()}
