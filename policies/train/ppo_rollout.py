"""PPO's rollout collection: one rollout worker's worlds played by its copy of the network.

``PPOCollector`` is what every rollout worker of a PPO run (``policies.train.ppo``) runs, in the
learner's process (``ppo.rollout_workers: 1``, the learner's own network) or in a Ray actor
(``policies.ray_workers.PPORolloutActor``, a copy loaded with the learner's weights before each
rollout). It owns a ``BatchedSearchEnv`` of its rows, the current observation, each row's
recurrent state and running episode return, and its seed stream:

* ``start(env)`` builds a fresh batch, in ``env`` (a scenario the learner drew) or in the run's
  environment (from a pool of ``ppo.world_pool_size`` pre-generated worlds when that is set and
  neither scenarios nor world files are), resets it with the worker's next seed and zeroes every
  row's state and return;
* ``collect()`` plays ``rollout_steps`` decisions in all rows, sampling from the masked policy
  (``policies.losses.sample_actions``), and returns a ``PPORollout``: per step the observation,
  mask, action, its log-probability, V(s_t), reward, energy flown, ends, and the value a
  truncated episode bootstraps from (as ``policies.train.rollout`` does for A3C); V(s_T) of the
  state the rollout ends in; the recurrent state of every row at the rollout's start (a row's
  state is zeroed after its episode ends); the episodes that finished.

The targets are the learner's: each rollout's rows are independent, so the rollouts of several
workers are concatenated row-wise (``concat_rollouts``) and their targets computed once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple, Protocol

import numpy as np
import torch
from torch import Tensor

from companion.worlds import WorldPool
from policies.batched_env import BatchedSearchEnv
from policies.env_config import EnvConfig
from policies.losses import masked_logits, sample_actions
from policies.networks import PolicyNet, obs_to_tensors
from policies.train.config import TrainConfig
from policies.train.rollout import EpisodeStats, _episode_stats, truncation_values

SEED_STRIDE = 1_000_003  # a worker's next batch is reset with its seed advanced by rows x this


class PPORollout(NamedTuple):
    """One rollout of N rows x T steps before its targets: tensors (T, N, ...), but ``bootstrap``
    (N,) and ``state0`` (N, ...). ``ended`` / ``cut``: the episode terminated / was truncated in
    that step; ``resets``: 1.0 where the row's state was zeroed before that step."""

    obs: dict[str, Tensor]
    actions: Tensor
    logp: Tensor
    values: Tensor
    rewards: Tensor
    energy_j: Tensor
    ended: Tensor
    cut: Tensor
    trunc_values: Tensor
    resets: Tensor
    bootstrap: Tensor
    state0: Tensor
    episodes: tuple[EpisodeStats, ...]


class Rollouts(Protocol):
    """The rollout workers of a PPO run as the learner sees them: all N rows of the run."""

    def start(self, env: EnvConfig | None) -> None:
        """A fresh batch in every worker: in ``env`` (a drawn scenario), or the run's environment."""

    def collect(self) -> PPORollout:
        """One rollout of all rows with the learner's current weights."""

    def close(self) -> None:
        """Release the workers."""


def concat_rollouts(parts: Sequence[PPORollout]) -> PPORollout:
    """The rollouts of several workers as one of all their rows, in the order given."""
    if len(parts) == 1:
        return parts[0]

    def rows(field: str, dim: int = 1) -> Tensor:
        return torch.cat([getattr(p, field) for p in parts], dim=dim)

    return PPORollout(
        obs={k: torch.cat([p.obs[k] for p in parts], dim=1) for k in parts[0].obs},
        actions=rows("actions"), logp=rows("logp"), values=rows("values"), rewards=rows("rewards"),
        energy_j=rows("energy_j"), ended=rows("ended"), cut=rows("cut"), trunc_values=rows("trunc_values"),
        resets=rows("resets"), bootstrap=rows("bootstrap", 0), state0=rows("state0", 0),
        episodes=tuple(e for p in parts for e in p.episodes))


class PPOCollector:
    """One rollout worker's batch and the state carried between its rollouts (module docstring).

    Args:
        config: the run's config (``rollout_steps``, ``env``, ``ppo.world_pool_size``).
        model: the network the worker acts with (its weights are the caller's to set).
        num_envs: the rows of this worker's batch.
        seed: the worker's seed (``policies.train.session.worker_seed``): its worlds' seed stream.
        generator: samples the actions (in the learner's process: the learner's own, which also
            shuffles the minibatches, so that a one-worker run is today's run exactly).
    """

    def __init__(self, config: TrainConfig, model: PolicyNet, num_envs: int, seed: int,
                 generator: torch.Generator) -> None:
        self.config, self.model, self.n = config, model, int(num_envs)
        self.generator = generator
        self.env_seed = int(seed)
        self.table = config.env.edge_table()
        self._env: BatchedSearchEnv | None = None
        self.obs: dict[str, Any] = {}
        self.state = model.initial_state(self.n)
        self.returns = np.zeros(self.n)

    @property
    def env(self) -> BatchedSearchEnv:
        if self._env is None:
            raise RuntimeError("PPOCollector.start() builds the batch before the first rollout")
        return self._env

    def start(self, env: EnvConfig | None) -> None:
        """A fresh batch (module docstring), reset; the rows start fresh states."""
        env_cfg, pool = env if env is not None else self.config.env, None
        p = self.config.ppo
        if env is None and p.world_pool_size > 0 and not env_cfg.world_files and not env_cfg.scenario.enabled:
            pool = WorldPool.generate(p.world_pool_size, self.env_seed % 2**30, env_cfg.world)
        self._env = BatchedSearchEnv(self.n, env_cfg, table=self.table, world_pool=pool)
        self.obs, _ = self._env.reset(seed=self.env_seed % 2**30)
        self.env_seed += self.n * SEED_STRIDE  # the next batch plays other worlds
        self.state = self.model.initial_state(self.n)
        self.returns = np.zeros(self.n)

    def close(self) -> None:
        """Nothing to release (the Protocol's; the batch goes with the collector)."""

    @torch.no_grad()
    def collect(self) -> PPORollout:
        """Play rollout_steps decisions in all rows (module docstring)."""
        env, T, n = self.env, self.config.rollout_steps, self.n
        state0 = self.state.clone()
        state = self.state
        cols: dict[str, list[Any]] = {k: [] for k in ("obs", "actions", "logp", "values", "rewards", "ended",
                                                      "cut", "trunc_values", "energy_j", "resets")}
        resets = torch.zeros(n)
        episodes: list[EpisodeStats] = []
        for _ in range(T):
            x = obs_to_tensors(self.obs)
            out = self.model.forward_obs(x, state)
            actions = sample_actions(out.logits, x["action_mask"], self.generator)
            logp_all = torch.log_softmax(masked_logits(out.logits, x["action_mask"]), dim=-1)
            obs, reward, terminated, truncated, infos = env.step(actions.numpy())
            done = terminated | truncated
            self.returns += reward
            energy = infos["step_energy_j"]
            if done.any():  # a finished row's info is already its next episode's
                energy = np.where(done, infos["final_info"]["step_energy_j"], energy)
            cols["trunc_values"].append(truncation_values(self.model, infos, truncated, out.state))
            for row in np.flatnonzero(done):
                episodes.append(_episode_stats(infos["final_info"], int(row), float(self.returns[row])))
                self.returns[row] = 0.0
            cols["obs"].append({k: v.clone() for k, v in x.items()})
            cols["actions"].append(actions)
            cols["logp"].append(logp_all.gather(-1, actions.unsqueeze(-1)).squeeze(-1))
            cols["values"].append(out.value)
            cols["rewards"].append(torch.from_numpy(reward.astype(np.float32)))
            cols["energy_j"].append(torch.from_numpy(np.asarray(energy, dtype=np.float32)))
            cols["ended"].append(torch.from_numpy(terminated.copy()))
            cols["cut"].append(torch.from_numpy(truncated.copy()))
            cols["resets"].append(resets)
            keep = torch.from_numpy((~done).astype(np.float32))
            resets = 1.0 - keep
            state = out.state * keep.unsqueeze(1)
            self.obs = obs
        bootstrap = self.model.forward_obs(obs_to_tensors(self.obs), state).value
        self.state = state
        col = {k: torch.stack(v) for k, v in cols.items() if k != "obs"}
        return PPORollout(
            obs={k: torch.stack([o[k] for o in cols["obs"]]) for k in cols["obs"][0]},
            actions=col["actions"], logp=col["logp"], values=col["values"], rewards=col["rewards"],
            energy_j=col["energy_j"], ended=col["ended"], cut=col["cut"], trunc_values=col["trunc_values"],
            resets=col["resets"], bootstrap=bootstrap, state0=state0, episodes=tuple(episodes))
