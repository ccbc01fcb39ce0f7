"""One worker's share of A3C: roll a batch of environments forward and compute the gradient.

``RolloutRunner`` owns a ``BatchedSearchEnv`` of N worlds, the current observation, the
recurrent state of each row and the running episode returns. ``gradients()`` plays
``rollout_steps`` decisions in all N worlds with the worker's local copy of the network
(sampling from the masked policy), computes ``policies.losses.a3c_loss`` and back-propagates;
the caller pushes the gradients into the global network.

Episode boundaries (the batched environment auto-resets in the same step):

* the recurrent state of a row whose episode ended is zeroed before the next decision, so a new
  search starts from the same state as in flight (``LearnedPlanner.reset``); gradients flow
  through the state across the rollout's steps (truncated back-propagation through time) but
  not across an episode boundary;
* the value a step bootstraps from is V(s_{t+1}) of the *same* episode: 0 after termination
  (the budget is spent), V(final observation) with the pre-reset state after a truncation
  (``max_steps``), and V(s_T) at the rollout's end.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from policies.batched_env import BatchedSearchEnv
from policies.losses import LossConfig, a3c_loss, sample_actions
from policies.networks import PolicyNet, obs_to_tensors


class EpisodeStats(NamedTuple):
    """One finished training episode (sampled policy)."""

    episode_return: float
    search_efficiency_pct: float
    coverage_pct: float
    entropy_reduction_pct: float
    steps: int
    found: int
    n_targets: int


class UpdateStats(NamedTuple):
    """What one worker update did: its environment steps, finished episodes and loss terms."""

    env_steps: int
    episodes: tuple[EpisodeStats, ...]
    loss: float
    policy_loss: float
    value_loss: float
    entropy: float
    valid_loss: float
    grad_norm: float
    advantage_mean: float
    return_mean: float


class _Rollout(NamedTuple):
    logits: Tensor
    valid_logits: Tensor
    values: Tensor
    masks: Tensor
    actions: Tensor
    rewards: Tensor
    next_values: Tensor
    ends: Tensor
    energy_j: Tensor


def _episode_stats(final_info: dict[str, Any], row: int, episode_return: float) -> EpisodeStats:
    f = final_info
    return EpisodeStats(float(episode_return), float(f["search_efficiency_pct"][row]),
                        float(f["coverage_pct"][row]), float(f["entropy_reduction_pct"][row]),
                        int(f["steps"][row]), int(f["found"][row]), int(f["n_targets"][row]))


@torch.no_grad()
def truncation_values(model: Any, infos: dict[str, Any], truncated: np.ndarray, state: Tensor) -> Tensor:
    """(N,) V(final observation) of the rows truncated this step (0 elsewhere); model is the policy
    network (its ``forward_obs``), state its (N, ...) recurrent state before the step."""
    values = torch.zeros(len(truncated))
    rows = np.flatnonzero(truncated)
    if rows.size == 0:
        return values
    finals = [infos["final_obs"][r] for r in rows]
    obs = {k: np.stack([f[k] for f in finals]) for k in finals[0]}
    idx = torch.from_numpy(rows)
    values[idx] = model.forward_obs(obs_to_tensors(obs), state[idx]).value
    return values


class RolloutRunner:
    """A worker's environments and the state carried between its updates (module docstring).

    Args:
        env: the worker's batched environment (reset here with ``seed``).
        model: the worker's local network (synchronised from the global one by the caller).
        loss: loss coefficients; rollout_steps: decisions per environment per update.
        seed: seeds the environments' worlds and the action sampling.
        grad_clip_norm: the gradient is clipped to this global L2 norm.
    """

    def __init__(self, env: BatchedSearchEnv, model: PolicyNet, loss: LossConfig, rollout_steps: int,
                 seed: int, grad_clip_norm: float) -> None:
        self.env, self.model, self.loss = env, model, loss
        self.rollout_steps = int(rollout_steps)
        self.grad_clip_norm = float(grad_clip_norm)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.obs, _ = env.reset(seed=int(seed))
        self.n = env.num_envs
        self.state = model.initial_state(self.n)
        self.returns = np.zeros(self.n, dtype=np.float64)

    def gradients(self) -> tuple[list[Tensor], UpdateStats]:
        """Play one rollout, back-propagate its loss; returns the local parameters' gradients
        (clipped; the tensors are the parameters' ``.grad``, overwritten by the next call)."""
        rollout, episodes = self._collect()
        terms = a3c_loss(self.loss, *rollout)
        params = list(self.model.parameters())
        for p in params:
            p.grad = None
        terms.total.backward()
        for p in params:
            if p.grad is None:
                p.grad = torch.zeros_like(p)
        norm = torch.nn.utils.clip_grad_norm_(params, self.grad_clip_norm)
        grads = [p.grad for p in params if p.grad is not None]
        stats = UpdateStats(self.rollout_steps * self.n, tuple(episodes), float(terms.total.detach()),
                            float(terms.policy), float(terms.value), float(terms.entropy), float(terms.valid),
                            float(norm), float(terms.advantage_mean), float(terms.return_mean))
        return grads, stats

    def _collect(self) -> tuple[_Rollout, list[EpisodeStats]]:
        cols: dict[str, list[Tensor]] = {k: [] for k in ("logits", "valid", "values", "masks", "actions",
                                                         "rewards", "terminated", "truncated", "trunc_value",
                                                         "energy_j")}
        episodes: list[EpisodeStats] = []
        state = self.state
        for _ in range(self.rollout_steps):
            x = obs_to_tensors(self.obs)
            out = self.model.forward_obs(x, state)
            actions = sample_actions(out.logits.detach(), x["action_mask"], self.generator)
            obs, reward, terminated, truncated, infos = self.env.step(actions.numpy())
            done = terminated | truncated
            self.returns += reward
            energy = infos["step_energy_j"]
            if done.any():  # a finished row's info is already its next episode's
                energy = np.where(done, infos["final_info"]["step_energy_j"], energy)
            cols["trunc_value"].append(truncation_values(self.model, infos, truncated, out.state))
            for row in np.flatnonzero(done):
                episodes.append(_episode_stats(infos["final_info"], int(row), self.returns[row]))
                self.returns[row] = 0.0
            keep = torch.from_numpy((~done).astype(np.float32)).unsqueeze(1)
            state = out.state * keep
            for key, value in (("logits", out.logits), ("valid", out.valid_logits), ("values", out.value),
                               ("masks", x["action_mask"]), ("actions", actions),
                               ("rewards", torch.from_numpy(reward.astype(np.float32))),
                               ("energy_j", torch.from_numpy(np.asarray(energy, dtype=np.float32))),
                               ("terminated", torch.from_numpy(terminated)),
                               ("truncated", torch.from_numpy(truncated))):
                cols[key].append(value)
            self.obs = obs
        with torch.no_grad():
            bootstrap = self.model.forward_obs(obs_to_tensors(self.obs), state).value
        self.state = state.detach()
        values = torch.stack(cols["values"])
        ended, cut = torch.stack(cols["terminated"]), torch.stack(cols["truncated"])
        next_values = torch.cat([values[1:].detach(), bootstrap.unsqueeze(0)])
        next_values = torch.where(cut, torch.stack(cols["trunc_value"]), next_values)
        next_values = next_values.masked_fill(ended, 0.0)
        keys = ("logits", "valid", "masks", "actions", "rewards", "energy_j")
        stack = {k: torch.stack(cols[k]) for k in keys}
        rollout = _Rollout(stack["logits"], stack["valid"], values, stack["masks"], stack["actions"],
                           stack["rewards"], next_values, ended | cut, stack["energy_j"])
        return rollout, episodes
