"""The gymnasium search environment: one UAV searching one world over the motion primitive lattice.

Built on ``companion.core.simulate.SearchBatch`` (through ``policies.env_core``), the same mechanism
as the benchmark and the flight daemon's model, and on ``companion.core.observation``, so a policy
sees in flight what it saw in training.

* **Action**: ``Discrete(A)``, A = the lattice's ``max_edges_per_vertex``: the index of an edge
  among those leaving the current vertex (``table.action_table[vertex, action]``). Valid
  actions (the edge exists, every sensing sample stays inside the area and out of no-fly cells,
  the vehicle can still brake to a hover inside the area afterwards, the energy fits the budget
  left) are given as ``obs["action_mask"]``, ``info["action_mask"]`` and ``action_masks()``
  (the sb3-contrib convention).
* **Invalid actions** (``EnvConfig.invalid_action``): ``"noop"`` (default) flies nothing,
  senses nothing, spends no energy, counts as a step, keeps the previous action, sets
  ``info["invalid_action"]`` and is charged ``reward.invalid_action_penalty`` (0 by default:
  a masked policy never picks one). This is what lets unmasked tools (gymnasium's env checker,
  random agents) run the environment. ``"raise"`` makes it a ValueError that changes nothing,
  for training and evaluation code that wants a masking bug to stop the run.
* **Observation**: a ``Dict`` of float32 ``Box`` spaces ``{"maps", "position",
  "previous_action", "vertex", "action_mask"}`` (``companion.core.observation`` has the layout). A
  dictionary because the parts have different shapes and feed different parts of the network
  (a map encoder, small MLPs for position and vertex), and because the mask must travel with
  the observation through vector wrappers and rollout buffers to reach the sampling step
  (the reference implementation sampled unmasked actions). float32 throughout so the policy
  takes the arrays as tensors without conversion.
* **Reward**: ``policies.reward`` (entropy reduction, belief mass seen, target bonus, cost).
* **Episodes**: ``reset(seed)`` generates a world (``companion.worlds.world.generate_world`` with a
  seed drawn from the environment's generator) or cycles through a list of worlds / world
  files; ``options={"world": World | path}`` forces one episode's world. The episode
  *terminates* when no valid primitive remains (the budget is spent), and is *truncated* after
  ``max_steps`` steps if that is set. Stepping a terminated episode raises RuntimeError.
* **Info** (reset and step): ``action_mask`` (A,) bool, ``found``, ``n_targets``,
  ``search_efficiency_pct`` (targets found, latched at the found threshold, / present),
  ``coverage_pct`` and ``entropy_reduction_pct`` (``companion.core.metrics``, against the prior),
  ``budget_left_j``, ``energy_used_j``, ``step_energy_j`` (J, the energy of the step just
  flown), ``steps``, ``world_seed``, ``invalid_action`` and the weighted reward terms
  ``reward_entropy``, ``reward_coverage``, ``reward_cost``, ``reward_target`` (zeros at reset).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from companion.core.observation import ObservationLayout, observation_layout
from companion.core.search import EdgeTable
from companion.worlds import World, WorldPool, load_world
from policies.env_config import EnvConfig
from policies.env_core import ClearMemo, SearchRows, WorldSource, offers_a_start, row_info

ObsDict = dict[str, npt.NDArray[np.float32]]
WorldRef = World | str | Path
ENV_ID = "UAVSearch-v0"


def observation_space(layout: ObservationLayout) -> spaces.Dict:
    """The gymnasium space of one observation: a Dict of float32 Box(0, 1) in layout order."""
    return spaces.Dict({e.name: spaces.Box(0.0, 1.0, e.shape, dtype=np.float32) for e in layout.entries},
                       sort_keys=False)


def resolve_world(ref: Any, where: str) -> World:
    """A World from a World or a world-file path (errors name ``where``)."""
    if isinstance(ref, World):
        return ref
    if isinstance(ref, str | Path):
        return load_world(ref)
    raise ValueError(f"{where} must be a World or a world-file path, got {type(ref).__name__}")


def world_source(config: EnvConfig, worlds: Sequence[WorldRef] | None = None,
                 pool: WorldPool | None = None) -> WorldSource:
    """Worlds given (or config.world_files) to cycle through, else worlds generated under config.world
    (taken from ``pool`` by their seed if given)."""
    refs: Sequence[Any] = config.world_files if worlds is None else worlds
    if isinstance(refs, str | Path | World):
        raise ValueError("worlds must be a list of Worlds or world-file paths, not a single one")
    if pool is not None and not isinstance(pool, WorldPool):
        raise ValueError(f"world_pool must be a companion.worlds.world.WorldPool, got {type(pool).__name__}")
    listed = tuple(resolve_world(r, f"worlds[{k}]") for k, r in enumerate(refs))
    return WorldSource(config.world, listed, pool)


def check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


class SearchEnv(gymnasium.Env[dict[str, Any], np.int64]):
    """One search over the lattice as a gymnasium environment (module docstring).

    Args:
        config: environment settings (default: ``EnvConfig()``, the paper's setting).
        worlds: worlds or world files to cycle through (default: ``config.world_files``; empty =
            generate a world per episode).
        table: a prebuilt edge table of the config's lattice (default: built and cached).
        world_offset: list position of the first episode when the first reset is unseeded.
        world_stride: how far the list position moves per episode (a batch of N uses N).
        world_pool: generated worlds are taken from this pool by their seed
            (``companion.worlds.world.WorldPool``, generated under ``config.world``) instead of
            generated per episode.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium's class attribute)

    def __init__(self, config: EnvConfig | None = None, *, worlds: Sequence[WorldRef] | None = None,
                 table: EdgeTable | None = None, world_offset: int = 0, world_stride: int = 1,
                 world_pool: WorldPool | None = None) -> None:
        self.config = config or EnvConfig()
        self.table = table if table is not None else self.config.edge_table()
        self.source = world_source(self.config, worlds, world_pool)
        self.world_offset = check_int("world_offset", world_offset, 0)
        self.world_stride = check_int("world_stride", world_stride, 1)
        lat = self.table.lattice
        self.layout = observation_layout(self.config.observation, self.table.n_actions, lat.n_vertices)
        self.observation_space = observation_space(self.layout)
        self.action_space = spaces.Discrete(self.table.n_actions)
        self._rows: SearchRows | None = None
        self._cursor: int | None = None
        self._memo: ClearMemo | None = None  # shared by every episode (same table and grid)

    @property
    def rows(self) -> SearchRows:
        """The engine of the running episode (its ``batch`` is the SearchBatch of N = 1)."""
        if self._rows is None:
            raise RuntimeError("call reset() before using the environment")
        return self._rows

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[ObsDict, dict[str, Any]]:
        """Start an episode: the next world (or ``options["world"]``), vehicle hovering at its start."""
        forced = _forced_world(options)
        super().reset(seed=seed)
        if seed is not None:
            self._cursor = int(seed)
        elif self._cursor is None:
            self._cursor = self.world_offset
        else:
            self._cursor += self.world_stride
        # a forced world is played whatever is drawn: the drawn one is not checked
        world, rng = self.source.draw(self.np_random, self._cursor, None if forced else self._playable)
        self._rows = SearchRows(self.config, self.table, self.source, [forced or world], [rng], self._memo)
        self._memo = self._rows.batch.memo
        return self._observe()

    def step(self, action: Any) -> tuple[ObsDict, SupportsFloat, bool, bool, dict[str, Any]]:
        """Fly primitive ``action`` (an index among the current vertex's edges)."""
        rows = self.rows
        a = np.asarray(action)
        if a.size != 1:
            raise ValueError(f"action must be one integer, got shape {a.shape}")
        reward, terminated, truncated = rows.step(a.reshape(1))
        obs, info = self._observe()
        return obs, float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def _playable(self, world: World) -> bool:
        """A generated world is played only if its start offers a first primitive (else redrawn)."""
        return offers_a_start(self.table, world, self.config, self._memo)

    def action_masks(self) -> npt.NDArray[np.bool_]:
        """(A,) bool valid actions at the current node."""
        return self.rows.mask()[0].copy()

    def _observe(self) -> tuple[ObsDict, dict[str, Any]]:
        prob = self.rows.batch.prob
        return {k: v[0] for k, v in self.rows.observe(prob=prob).items()}, row_info(self.rows.info(prob), 0)


def _forced_world(options: dict[str, Any] | None) -> World | None:
    if options is None:
        return None
    if not isinstance(options, dict):
        raise ValueError(f"reset options must be a dict, got {type(options).__name__}")
    unknown = sorted(set(options) - {"world"})
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown} (known: ['world'])")
    return resolve_world(options["world"], "options['world']") if "world" in options else None


def register() -> None:
    """Register ``ENV_ID`` with gymnasium (done on import): ``gymnasium.make(ENV_ID, config=...)``
    gives a SearchEnv, ``gymnasium.make_vec(ENV_ID, N, vectorization_mode="vector_entry_point")``
    a BatchedSearchEnv."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(ENV_ID, entry_point="policies.env:SearchEnv",
                           vector_entry_point="policies.batched_env:BatchedSearchEnv")


register()
