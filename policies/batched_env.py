"""N search environments stepped at once in numpy, for training: a gymnasium ``VectorEnv``.

All N worlds live in one ``companion.core.simulate.SearchBatch``; one ``step`` flies N primitives,
fuses N sets of readings, computes N rewards and builds the N observations with vectorized
numpy. Each row is exactly a ``policies.env.SearchEnv`` (same engine, ``policies.env_core``):

* ``reset(seed=s)`` seeds row i with ``s + i`` (a list of N seeds is also accepted; ``None``
  draws fresh entropy, or continues each row's generator after the first reset), as
  ``gymnasium.vector.SyncVectorEnv`` does for its sub-environments.
* A world list is cycled with stride N by default: row i plays list positions ``i, i + N,
  i + 2N, ...`` after an unseeded first reset (``seed + i, seed + i + N, ...`` after a seeded
  one), so the rows do not replay each other's worlds. Row i is then the single environment
  ``SearchEnv(config, worlds=..., world_offset=i, world_stride=N)``.

Auto-reset convention: ``AutoresetMode.SAME_STEP`` (gymnasium's name). When row i terminates
(no valid primitive left) or is truncated (``max_steps``) in a step, that same step returns the
reward, ``terminated[i]`` / ``truncated[i]`` of the finished episode, but ``obs`` and the
top-level info of row i already belong to its next episode (its next world, drawn from row i's
generator); the finished episode's last observation is ``infos["final_obs"][i]`` (a dict of
unbatched arrays) and its last info ``infos["final_info"]`` (arrays, valid where
``infos["_final_info"]``). Info arrays follow gymnasium's vector layout: ``infos[key]`` is
(N, ...) and ``infos["_" + key]`` says which rows have it (all rows for the step keys).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from companion.core.observation import observation_layout
from companion.core.search import EdgeTable
from companion.worlds import World, WorldPool
from policies.env import WorldRef, _forced_world, check_int, observation_space, world_source
from policies.env_config import EnvConfig
from policies.env_core import ClearMemo, SearchRows, offers_a_start

BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float64]


class BatchedSearchEnv(VectorEnv[dict[str, Any], npt.NDArray[np.int64], Any]):
    """N searches over the lattice stepped together (module docstring).

    Args:
        num_envs: N, the number of worlds stepped at once (>= 1).
        config: environment settings (default: ``EnvConfig()``).
        worlds: worlds or world files to cycle through (default: ``config.world_files``; empty =
            generate worlds). All worlds of a batch must share one grid.
        table: a prebuilt edge table of the config's lattice.
        world_stride: list positions a row moves per episode (default: N).
        world_pool: generated worlds are taken from this pool by their seed (see
            ``policies.env.SearchEnv``).
    """

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}  # noqa: RUF012

    def __init__(self, num_envs: int, config: EnvConfig | None = None, *,
                 worlds: Sequence[WorldRef] | None = None, table: EdgeTable | None = None,
                 world_stride: int | None = None, world_pool: WorldPool | None = None) -> None:
        self.num_envs = check_int("num_envs", num_envs, 1)
        self.config = config or EnvConfig()
        self.table = table if table is not None else self.config.edge_table()
        self.source = world_source(self.config, worlds, world_pool)
        grids = {w.grid for w in self.source.worlds} or {self.config.world.grid}
        if len(grids) != 1:
            raise ValueError(f"the worlds of one batch must share a grid, got {sorted(map(str, grids))}")
        stride = self.num_envs if world_stride is None else world_stride
        self.world_stride = check_int("world_stride", stride, 1)
        self.layout = observation_layout(self.config.observation, self.table.n_actions,
                                         self.table.lattice.n_vertices)
        self.single_observation_space = observation_space(self.layout)
        self.single_action_space = spaces.Discrete(self.table.n_actions)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator] = []
        self._cursors = np.zeros(self.num_envs, dtype=np.int64)
        self._rows: SearchRows | None = None
        self._memo: ClearMemo | None = None

    @property
    def rows(self) -> SearchRows:
        """The engine (its ``batch`` is the SearchBatch of all N worlds)."""
        if self._rows is None:
            raise RuntimeError("call reset() before using the environment")
        return self._rows

    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start N new episodes (seeding as in the module docstring); returns (obs, infos)."""
        forced = _forced_world(options)
        seeds = self._seeds(seed)
        if not self._rngs:
            self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
            self._cursors = np.arange(self.num_envs, dtype=np.int64) - self.world_stride
        for i, s in enumerate(seeds):
            if s is not None:
                self._rngs[i] = seeding.np_random(s)[0]
                self._cursors[i] = s
            else:
                self._cursors[i] += self.world_stride
        playable = None if forced else self._playable  # a forced world is played whatever is drawn
        worlds, rngs = zip(*(self.source.draw(self._rngs[i], int(self._cursors[i]), playable)
                             for i in range(self.num_envs)), strict=True)
        first: list[World] = [forced or w for w in worlds]
        self._rows = SearchRows(self.config, self.table, self.source, first, list(rngs), self._memo)
        self._memo = self._rows.batch.memo
        prob = self._rows.batch.prob
        return self._rows.observe(prob=prob), _vector_info(self._rows.info(prob))

    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        if isinstance(seed, Sequence) and not isinstance(seed, str) and len(seed) == self.num_envs:
            return [None if s is None else check_int(f"seed[{k}]", s, 0) for k, s in enumerate(seed)]
        raise ValueError(f"seed must be None, an integer or a list of {self.num_envs} seeds, got {seed!r}")

    def step(self, actions: npt.ArrayLike
             ) -> tuple[dict[str, Any], FloatArray, BoolArray, BoolArray, dict[str, Any]]:
        """Fly one primitive in every world; finished rows restart at once (SAME_STEP)."""
        rows = self.rows
        reward, terminated, truncated = rows.step(np.asarray(actions))
        prob = rows.batch.prob
        obs, info = rows.observe(prob=prob), rows.info(prob)
        done = terminated | truncated
        if not done.any():
            return obs, reward, terminated, truncated, _vector_info(info)
        idx = np.flatnonzero(done)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in idx:
            final_obs[i] = {k: v[i].copy() for k, v in obs.items()}
        final_info = _vector_info(info, done)
        worlds, rngs = [], []
        for i in idx:
            self._cursors[i] += self.world_stride
            w, r = self.source.draw(self._rngs[i], int(self._cursors[i]), self._playable)
            worlds.append(w)
            rngs.append(r)
        rows.restart(idx, worlds, rngs)
        prob = rows.batch.prob
        fresh_obs, fresh_info = rows.observe(idx, prob), rows.info(prob, idx)
        for k, v in fresh_obs.items():
            obs[k][idx] = v
        for k, v in fresh_info.items():
            info[k][idx] = v
        infos = _vector_info(info)
        infos.update({"final_obs": final_obs, "_final_obs": done.copy(), "final_info": final_info,
                      "_final_info": done.copy()})
        return obs, reward, terminated, truncated, infos

    def _playable(self, world: World) -> bool:
        """A generated world is played only if its start offers a first primitive (else redrawn)."""
        return offers_a_start(self.table, world, self.config, self._memo)

    def action_masks(self) -> BoolArray:
        """(N, A) bool valid actions of every world."""
        return self.rows.mask().copy()


def _vector_info(info: dict[str, np.ndarray], present: BoolArray | None = None) -> dict[str, Any]:
    """gymnasium's vector info layout: each key plus ``_key``, the rows that have it."""
    n = next(iter(info.values())).shape[0]
    mask = np.ones(n, dtype=bool) if present is None else present
    out: dict[str, Any] = {}
    for k, v in info.items():
        if present is None:
            out[k] = v
        else:
            out[k] = np.zeros_like(v)
            out[k][present] = v[present]
        out[f"_{k}"] = mask.copy()
    return out
