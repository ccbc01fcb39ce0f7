"""PPO (Schulman et al. 2017), synchronous and batched: ``companion train CONFIG`` with ``algo: ppo``.

``ppo.num_envs`` worlds are stepped at once (one batched forward pass of the network per
decision), then the learner learns from that rollout:

1. Rollout (``policies.train.ppo_rollout.PPOCollector``): ``rollout_steps`` decisions in all N
   worlds with the current network, sampling from the masked policy; stored per step: the
   observation, mask, action, its log-probability, V(s_t), reward, ends, and the value a
   truncated episode bootstraps from (as ``policies.train.rollout`` does for A3C). The recurrent
   state of every row at the rollout's start is stored too; a row's state is zeroed after its
   episode ends. Without ``ray_address`` one collector steps all N worlds in this process with
   the learner's network (``ppo.rollout_workers`` is then 1); with ``ray_address`` set,
   ``ppo.rollout_workers`` = K Ray actors (``policies.ray_workers.RayRollouts``) each run the
   same collector over N / K worlds of their own (their own seed stream and world pool, from
   the run's seed and the worker's index, ``policies.train.session.worker_seed``) with a copy
   of the network: each update the learner broadcasts its weights once (``ray.put``), every
   actor plays its rollout, and the learner concatenates their rows in worker order.
2. Targets: the advantage is GAE(gae_lambda), the critic's target the paper's lambda-return
   (value_lambda), both from ``policies.losses`` (energy discounting included), computed once
   with the rollout's values, on the learner, over all rows.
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
4. Every ``ppo.validation_every_updates`` updates (and at the end) the learner's greedy policy
   plays ``ppo.validation_worlds`` worlds of seeds from ``ppo.validation_seed`` (seeds the
   benchmark never uses, ``policies.paper_benchmark.suites``) in the run's environment with the
   scenario randomisation off (``policies.train.validation``); its mean search efficiency is
   appended to ``RUN_DIR/validation.csv`` (env steps, wall s, search efficiency %, coverage %),
   beside the A3C's logs (episodes.csv, tb/, checkpoints).

Scenario randomisation (``env.scenario.enabled``): all worlds of one ``BatchedSearchEnv`` share
an area, so every ``ppo.scenario_every_updates`` updates the learner draws a new scenario
(``policies.env_config.draw_env``, from the run's seed) and every worker rebuilds its batch
on it. The switch falls on a rollout boundary: the episodes in flight are cut there, which the
targets already treat as a truncation (bootstrapped from V(s_T)), and every row starts a fresh
state.

The Ray session is the A3C's (``policies.ray_workers.ray_session``: a private local instance for
``ray_address: local``, else the cluster at the address, e.g. ``auto`` after ``ray start
--head``); the actors are created at each start of a run (a resumed run's from the checkpoint's
weights, broadcast before its first rollout) and released, with the session, when the run ends,
stops on Ctrl-C or SIGTERM, or fails.

One update = one rollout (``checkpoint_every_updates`` counts rollouts). The run is exactly
reproducible from its seed: in one process (one thread of sampling, the learner's generator,
which also shuffles the minibatches) and with Ray actors (each samples with its own generator;
the learner shuffles with one seeded apart from the workers'), though the two differ.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from policies.env_config import draw_env
from policies.losses import (
    gae,
    lambda_returns,
    masked_entropy,
    masked_logits,
    step_discounts,
    valid_loss,
)
from policies.networks import PolicyNet
from policies.ray_workers import RayRollouts, import_ray, ray_session
from policies.train.config import TrainConfig
from policies.train.ppo_rollout import PPOCollector, Rollouts
from policies.train.rollout import EpisodeStats, UpdateStats
from policies.train.session import (
    Session,
    TrainResult,
    budget_reached,
    current_lr,
    resume_checkpoint,
    stop_on_sigterm,
)
from policies.train.shared_adam import adam_step
from policies.train.validation import Validation, validate

__all__ = ["PPOTrainer", "train_ppo", "validate"]


class _Rollout:
    """One rollout of N rows x T steps with its targets (module docstring, steps 1 and 2),
    tensors (T, N, ...), ``state0`` (N, ...)."""

    def __init__(self, obs: dict[str, Tensor], actions: Tensor, logp: Tensor, values: Tensor,
                 resets: Tensor, state0: Tensor, advantages: Tensor, returns: Tensor) -> None:
        self.obs, self.actions, self.logp, self.values = obs, actions, logp, values
        self.resets, self.state0, self.advantages, self.returns = resets, state0, advantages, returns


def train_ppo(config: TrainConfig, resume: Path | str | bool | None = None,
              progress: bool = True) -> TrainResult:
    """Run (or resume) a PPO run; same contract as ``policies.train.a3c.train``. With
    ``ray_address`` set the rollout workers are Ray actors (module docstring), the Ray session
    ended when the run ends, however it ends."""
    path = resume_checkpoint(config, resume)
    if config.ray_address is not None:
        import_ray()  # fails before anything is written when Ray is missing
    session = Session(config, path, progress)
    previous = stop_on_sigterm()  # SIGTERM stops like Ctrl-C: a checkpoint is saved, then it re-raises
    try:
        with ray_session(config.ray_address, config.ppo.rollout_workers) as ray:
            if ray is not None:
                stop_on_sigterm()  # again: ray.init sets its own SIGTERM handler (sys.exit) in the driver
            trainer = PPOTrainer(session, ray)
            try:
                trainer.run()
            finally:
                checkpoint = session.save()
                trainer.close()
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    trainer.validate_and_log()
    return session.finish(checkpoint)


class PPOTrainer:
    """The loop of one start of a PPO run over a Session (model, Adam state, counters, logs).

    ``ray``: the ray module of an initialised Ray session, to run the ``ppo.rollout_workers``
    rollout workers as its actors; None: one worker in this process."""

    def __init__(self, session: Session, ray: Any = None) -> None:
        self.session = session
        self.config = config = session.config
        self.ppo = config.ppo
        seed = session.seed_of(0)
        torch.manual_seed(seed)
        self.scenario_rng = np.random.default_rng(seed)
        self.model: PolicyNet = session.model
        self.params = list(self.model.parameters())
        self.n = self.ppo.num_envs
        self.rollouts: Rollouts
        if ray is None:  # worker 0 samples with the learner's generator: one stream, as before workers
            self.generator = torch.Generator().manual_seed(seed)
            self.rollouts = PPOCollector(config, self.model, self.n, seed, self.generator)
        else:
            k = self.ppo.rollout_workers
            self.generator = torch.Generator().manual_seed(session.seed_of(k))  # a seed no worker has
            self.rollouts = RayRollouts(ray, config, self.model, [session.seed_of(i) for i in range(k)])
        self.start_worlds()

    # -- environment -------------------------------------------------------------------------
    def start_worlds(self) -> None:
        """Fresh batches in every worker (a new scenario, drawn here, when randomised)."""
        env_cfg = self.config.env
        if not env_cfg.scenario.enabled:
            self.rollouts.start(None)
            return
        self.rollouts.start(draw_env(env_cfg, self.scenario_rng))

    def close(self) -> None:
        self.rollouts.close()

    # -- the loop ---------------------------------------------------------------------------
    def run(self) -> None:
        s, c = self.session, self.session.counters
        while not budget_reached(self.config, c.env_steps, c.episodes):
            every = self.ppo.scenario_every_updates
            if self.config.env.scenario.enabled and c.updates > 0 and c.updates % every == 0:
                self.start_worlds()
            lr = current_lr(self.config, c.env_steps)
            rollout, episodes = self.collect()
            stats = self.learn(rollout, lr)
            steps = rollout.actions.numel()  # T x N: every worker's rows
            s.on_update(0, UpdateStats(steps, tuple(episodes), *stats), c.env_steps + steps, c.updates + 1,
                        c.episodes + len(episodes), lr)
            if c.updates % self.ppo.validation_every_updates == 0:
                self.validate_and_log()
            if s.checkpoint_due():
                s.save()

    @torch.no_grad()
    def collect(self) -> tuple[_Rollout, list[EpisodeStats]]:
        """One rollout of all rows and its targets (module docstring, steps 1 and 2)."""
        r = self.rollouts.collect()
        next_values = torch.cat([r.values[1:], r.bootstrap.unsqueeze(0)])
        next_values = torch.where(r.cut, r.trunc_values, next_values).masked_fill(r.ended, 0.0)
        loss_cfg = self.config.loss
        gamma = step_discounts(loss_cfg, r.energy_j, r.rewards)
        ends = r.ended | r.cut
        adv = gae(r.rewards, r.values, next_values, ends, gamma, loss_cfg.gae_lambda)
        returns = lambda_returns(r.rewards, next_values, ends, gamma, loss_cfg.value_lambda)
        if loss_cfg.normalize_advantages and adv.numel() > 1:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        targets = _Rollout(r.obs, r.actions, r.logp, r.values, r.resets, r.state0, adv, returns)
        return targets, list(r.episodes)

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
