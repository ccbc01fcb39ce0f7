"""PPO (Schulman et al. 2017), synchronous and batched: ``companion train CONFIG`` with ``algo: ppo``.

One process steps ``ppo.num_envs`` worlds at once in one ``BatchedSearchEnv`` (one batched
forward pass of the network per decision), then learns from that rollout:

1. Rollout: ``rollout_steps`` decisions in all N worlds with the current network, sampling from
   the masked policy (``policies.losses.sample_actions``); stored per step: the observation,
   mask, action, its log-probability, V(s_t), reward, ends, and the value a truncated episode
   bootstraps from (as ``policies.train.rollout`` does for A3C). The recurrent state of every
   row at the rollout's start is stored too; a row's state is zeroed after its episode ends.
2. Targets: the advantage is GAE(gae_lambda), the critic's target the paper's lambda-return
   (value_lambda), both from ``policies.losses`` (energy discounting included), computed once
   with the rollout's values.
3. ``ppo.epochs`` passes over the rollout in ``ppo.minibatches`` minibatches of *rows*: each
   minibatch replays its rows' whole sequences from their stored start state, zeroing the state
   at the same episode boundaries, so a recurrent core sees exactly the states it acted with
   (the feed-forward core, which carries no state, takes a minibatch's decisions in one pass).
   The loss of a minibatch is the clipped surrogate ``-min(r A, clip(r, 1 - eps, 1 + eps) A)``
   plus ``value_coef`` x the squared error to the lambda-returns, minus ``entropy_coef`` x the
   masked entropy, plus the valid-action loss (``policies.losses.valid_loss``, the A3C's); its
   gradient, clipped to ``optim.grad_clip_norm``, takes one Adam step
   (``policies.train.shared_adam``, the A3C's optimizer state, so checkpoints are the A3C's)
   at the schedule's learning rate for the run's environment-step count.
4. Every ``ppo.validation_every_updates`` updates (and at the end) the greedy policy plays
   ``ppo.validation_worlds`` worlds of seeds from ``ppo.validation_seed`` (seeds the benchmark
   never uses, ``policies.paper_benchmark.suites``) in the run's environment with the scenario
   randomisation off (``policies.train.validation``); its mean search efficiency is appended to
   ``RUN_DIR/validation.csv`` (env steps, wall s, search efficiency %, coverage %), beside the
   A3C's logs (episodes.csv, tb/, checkpoints).

Scenario randomisation (``env.scenario.enabled``): all N worlds of one ``BatchedSearchEnv`` share
an area, so every ``ppo.scenario_every_updates`` updates a new scenario is drawn
(``policies.env_config.draw_scenario``, from the run's seed) and the batch is rebuilt on it.
The switch falls on a rollout boundary: the episodes in flight are cut there, which the targets
already treat as a truncation (bootstrapped from V(s_T)), and every row starts a fresh state.

One update = one rollout (``checkpoint_every_updates`` counts rollouts). The run is exactly
reproducible from its seed (one process, one thread of sampling).
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from companion.worlds import WorldPool
from policies.batched_env import BatchedSearchEnv
from policies.env_config import draw_scenario, scenario_env
from policies.losses import (
    gae,
    lambda_returns,
    masked_entropy,
    masked_logits,
    sample_actions,
    step_discounts,
    valid_loss,
)
from policies.networks import PolicyNet, obs_to_tensors
from policies.train.config import TrainConfig
from policies.train.rollout import EpisodeStats, UpdateStats, _episode_stats, truncation_values
from policies.train.session import (
    Session,
    TrainResult,
    budget_reached,
    current_lr,
    resume_checkpoint,
    stop_on_sigterm,
    worker_seed,
)
from policies.train.shared_adam import adam_step
from policies.train.validation import Validation, validate

__all__ = ["PPOTrainer", "train_ppo", "validate"]

class _Rollout:
    """One rollout of N rows x T steps (module docstring, step 1), tensors (T, N, ...)."""

    def __init__(self, obs: dict[str, Tensor], actions: Tensor, logp: Tensor, values: Tensor,
                 resets: Tensor, state0: Tensor, advantages: Tensor, returns: Tensor) -> None:
        self.obs, self.actions, self.logp, self.values = obs, actions, logp, values
        self.resets, self.state0, self.advantages, self.returns = resets, state0, advantages, returns


def train_ppo(config: TrainConfig, resume: Path | str | bool | None = None,
              progress: bool = True) -> TrainResult:
    """Run (or resume) a PPO run; same contract as ``policies.train.a3c.train``."""
    path = resume_checkpoint(config, resume)
    session = Session(config, path, progress)
    trainer = PPOTrainer(session)
    previous = stop_on_sigterm()  # SIGTERM stops like Ctrl-C: a checkpoint is saved, then it re-raises
    try:
        trainer.run()
    finally:
        checkpoint = session.save()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    trainer.validate_and_log()
    return session.finish(checkpoint)


class PPOTrainer:
    """The loop of one start of a PPO run over a Session (model, Adam state, counters, logs)."""

    def __init__(self, session: Session) -> None:
        self.session = session
        self.config = config = session.config
        self.ppo = config.ppo
        seed = worker_seed(config, 0, session.start_index)
        torch.manual_seed(seed)
        self.generator = torch.Generator().manual_seed(seed)
        self.env_seed = seed
        self.scenario_rng = np.random.default_rng(seed)
        self.table = config.env.edge_table()
        self.model: PolicyNet = session.model
        self.params = list(self.model.parameters())
        self.n = self.ppo.num_envs
        self.env = self._make_env()
        self.returns = np.zeros(self.n)

    # -- environment -------------------------------------------------------------------------
    def _make_env(self) -> BatchedSearchEnv:
        """A fresh batch (a new scenario when randomised), reset; the rows start fresh states."""
        env_cfg = self.config.env
        pool = None
        if env_cfg.scenario.enabled:
            scenario = draw_scenario(env_cfg.scenario, env_cfg.sensor, self.scenario_rng,
                                     env_cfg.world.cell_m)
            env_cfg = scenario_env(env_cfg, scenario)
        elif self.ppo.world_pool_size > 0 and not env_cfg.world_files:
            pool = WorldPool.generate(self.ppo.world_pool_size, self.env_seed % 2**30, env_cfg.world)
        env = BatchedSearchEnv(self.n, env_cfg, table=self.table, world_pool=pool)
        self.obs, _ = env.reset(seed=self.env_seed % 2**30)
        self.env_seed += self.n * 1_000_003  # the next batch plays other worlds
        self.state = self.model.initial_state(self.n)
        self.returns = np.zeros(self.n)
        return env

    # -- the loop ---------------------------------------------------------------------------
    def run(self) -> None:
        s, c = self.session, self.session.counters
        while not budget_reached(self.config, c.env_steps, c.episodes):
            every = self.ppo.scenario_every_updates
            if self.config.env.scenario.enabled and c.updates > 0 and c.updates % every == 0:
                self.env = self._make_env()
            lr = current_lr(self.config, c.env_steps)
            rollout, episodes = self.collect()
            stats = self.learn(rollout, lr)
            steps = self.n * self.config.rollout_steps
            s.on_update(0, UpdateStats(steps, tuple(episodes), *stats), c.env_steps + steps, c.updates + 1,
                        c.episodes + len(episodes), lr)
            if c.updates % self.ppo.validation_every_updates == 0:
                self.validate_and_log()
            if s.checkpoint_due():
                s.save()

    @torch.no_grad()
    def collect(self) -> tuple[_Rollout, list[EpisodeStats]]:
        """Play rollout_steps decisions in all rows (module docstring, steps 1 and 2)."""
        T, n = self.config.rollout_steps, self.n
        state0 = self.state.clone()
        state = self.state
        cols: dict[str, list[Any]] = {k: [] for k in ("obs", "actions", "logp", "values", "rewards", "ended",
                                                      "cut", "trunc_value", "energy_j", "resets")}
        resets = torch.zeros(n)
        episodes: list[EpisodeStats] = []
        for _ in range(T):
            x = obs_to_tensors(self.obs)
            out = self.model.forward_obs(x, state)
            actions = sample_actions(out.logits, x["action_mask"], self.generator)
            logp_all = torch.log_softmax(masked_logits(out.logits, x["action_mask"]), dim=-1)
            obs, reward, terminated, truncated, infos = self.env.step(actions.numpy())
            done = terminated | truncated
            self.returns += reward
            energy = infos["step_energy_j"]
            if done.any():
                energy = np.where(done, infos["final_info"]["step_energy_j"], energy)
            cols["trunc_value"].append(truncation_values(self.model, infos, truncated, out.state))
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
        values = torch.stack(cols["values"])
        ended, cut = torch.stack(cols["ended"]), torch.stack(cols["cut"])
        next_values = torch.cat([values[1:], bootstrap.unsqueeze(0)])
        next_values = torch.where(cut, torch.stack(cols["trunc_value"]), next_values).masked_fill(ended, 0.0)
        rewards = torch.stack(cols["rewards"])
        loss_cfg = self.config.loss
        gamma = step_discounts(loss_cfg, torch.stack(cols["energy_j"]), rewards)
        ends = ended | cut
        adv = gae(rewards, values, next_values, ends, gamma, loss_cfg.gae_lambda)
        returns = lambda_returns(rewards, next_values, ends, gamma, loss_cfg.value_lambda)
        if loss_cfg.normalize_advantages and adv.numel() > 1:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        obs_t = {k: torch.stack([o[k] for o in cols["obs"]]) for k in cols["obs"][0]}
        return _Rollout(obs_t, torch.stack(cols["actions"]), torch.stack(cols["logp"]), values,
                        torch.stack(cols["resets"]), state0, adv, returns), episodes

    def learn(self, r: _Rollout, lr: float) -> tuple[float, ...]:
        """ppo.epochs x ppo.minibatches Adam steps on the rollout (module docstring, step 3);
        returns the last minibatch's loss terms, the gradient norm and the advantage/return means."""
        p, loss_cfg, o = self.ppo, self.config.loss, self.config.optim
        terms: dict[str, float] = {}
        norm = torch.zeros(())
        for _ in range(p.epochs):
            order = torch.randperm(self.n, generator=self.generator)
            for rows in order.chunk(p.minibatches):
                lg, vl, v = self.replay(r, rows)
                mask = r.obs["action_mask"][:, rows]
                logp = torch.log_softmax(masked_logits(lg, mask), dim=-1)
                logp = logp.gather(-1, r.actions[:, rows].unsqueeze(-1)).squeeze(-1)
                ratio = torch.exp(logp - r.logp[:, rows])
                adv = r.advantages[:, rows]
                surrogate = torch.min(ratio * adv, ratio.clamp(1.0 - p.clip_eps, 1.0 + p.clip_eps) * adv)
                policy = -surrogate.mean()
                value = (r.returns[:, rows] - v).pow(2).mean()
                entropy = masked_entropy(lg, mask).mean()
                valid = valid_loss(vl, mask, loss_cfg.valid_invalid_weight, loss_cfg.valid_valid_weight)
                total = policy + loss_cfg.value_coef * value - loss_cfg.entropy_coef * entropy + valid
                for q in self.params:
                    q.grad = None
                total.backward()
                norm = torch.nn.utils.clip_grad_norm_(self.params, o.grad_clip_norm)
                grads = [q.grad if q.grad is not None else torch.zeros_like(q) for q in self.params]
                adam_step(self.params, grads, self.session.adam, lr, o.betas, o.eps)
                terms = {"total": float(total.detach()), "policy": float(policy.detach()),
                         "value": float(value.detach()), "entropy": float(entropy.detach()),
                         "valid": float(valid.detach())}
        return (terms["total"], terms["policy"], terms["value"], terms["entropy"], terms["valid"],
                float(norm), float(r.advantages.mean()), float(r.returns.mean()))

    def replay(self, r: _Rollout, rows: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(T, B, A) logits and valid logits and (T, B) values of the rollout's ``rows`` under the
        current network, each row's sequence replayed from its stored start state with the
        state zeroed where its episodes ended (module docstring, step 3)."""
        T, b = r.actions.shape[0], int(rows.numel())
        if not self.model.config.recurrent:  # no state to carry: one pass over all T x B decisions
            flat = {k: v[:, rows].reshape(T * b, *v.shape[2:]) for k, v in r.obs.items()}
            out = self.model.forward_obs(flat, self.model.initial_state(T * b))
            return (out.logits.reshape(T, b, -1), out.valid_logits.reshape(T, b, -1),
                    out.value.reshape(T, b))
        state = r.state0[rows]
        logits, valids, values = [], [], []
        for t in range(T):
            state = state * (1.0 - r.resets[t, rows]).unsqueeze(1)
            out = self.model.forward_obs({k: v[t, rows] for k, v in r.obs.items()}, state)
            state = out.state
            logits.append(out.logits)
            valids.append(out.valid_logits)
            values.append(out.value)
        return torch.stack(logits), torch.stack(valids), torch.stack(values)

    # -- validation -------------------------------------------------------------------------
    def validate_and_log(self) -> Validation:
        """Validate now (once per update count) and append the row to validation.csv."""
        return self.session.validate_and_log(self.model)
