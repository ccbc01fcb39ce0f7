"""The A3C losses as the paper states them ("Training Losses"), with masked action sampling.

For a rollout of T steps of N environments (arrays (T, N); ``end[t]`` = the episode ended at
step t, terminated or truncated; ``next_value[t]`` = V(s_{t+1}) of the same episode: the next
step's value while it goes on, V(final observation) after a truncation, 0 after termination,
and the bootstrap V(s_T) at the rollout's last step)::

    lambda-return   G_t = r_t + gamma * (next_value_t + lambda_v * (1 - end_t) * (G_{t+1} - next_value_t))
                    (G_T = next_value_{T-1}: the rollout is cut with a bootstrap)
    TD error        delta_t = r_t + gamma * next_value_t - V(s_t)
    GAE             A_t = delta_t + gamma * lambda_a * (1 - end_t) * A_{t+1},   A_T = 0

gamma is per decision (the paper's), or, with ``discount_energy_j`` = E set, per E joules
flown: step t discounts by gamma_t = gamma ** (energy_t / E) (a semi-MDP discount). Primitives
differ ~4x in energy, and the mission ends on energy, not on a decision count: per decision, a
long primitive looks as cheap as a short one and the end of the budget stays out of sight.

    critic          L_value   = mean_t,n (G_t - V(s_t))^2            (lambda_v = 0.8, the paper's)
    actor           L_policy  = -mean_t,n log pi(a_t | s_t) * A_t     (A and G are constants)
    entropy bonus   L_entropy = mean_t,n H(pi(. | s_t))              (over valid actions only)
    valid loss      L_valid   = -mean_t,n sum_a [w_invalid (1 - y_a) log(1 - phi_a) + w_valid y_a log phi_a]
                    (y = the true valid-action mask, phi = sigmoid(valid_logits))

    total = L_policy + value_coef * L_value - entropy_coef * L_entropy + L_valid

The paper writes sums over t and the sign of each term loosely ("alpha_1 L_ent - alpha_2
L_actor + L_valid"); this is the minimised form that does what it describes (raise the log
probability of advantaged actions, raise the entropy, make phi predict the mask), with means
instead of sums so that the scale does not depend on T or N. With lambda_a = lambda_v and
next_value_t = V(s_{t+1}), G_t - V(s_t) = A_t exactly (tested).

Sampling is always masked: invalid actions get the logit ``MASKED_LOGIT`` (probability exactly
0 in float32), so they are never sampled (the reference implementation sampled unmasked
actions and relied on the valid head), and the entropy is that of the masked distribution.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Annotated, Any, NamedTuple

import pydantic.dataclasses
import torch
from pydantic import Field, Strict
from torch import Tensor
from torch.nn.functional import logsigmoid

from companion.configs import CONFIG, Flag, NonNegative, Positive, load_config

UnitInterval = Annotated[float, Strict(), Field(ge=0, le=1, allow_inf_nan=False)]

MASKED_LOGIT = -1.0e9


@pydantic.dataclasses.dataclass(frozen=True, config=CONFIG)
class LossConfig:
    """Coefficients of the losses (module docstring); defaults = the paper / its reference code.

    Attributes:
        gamma: discount per decision (the reference: 0.9).
        value_lambda: lambda of the critic's lambda-returns (the paper: 0.8).
        gae_lambda: lambda of the actor's generalised advantage estimate.
        entropy_coef: weight of the entropy bonus (the reference: 0.01).
        value_coef: weight of the critic loss.
        valid_invalid_weight: w_invalid of the valid loss, on actions that are invalid (0.1).
        valid_valid_weight: w_valid of the valid loss, on actions that are valid (0.001).
        normalize_advantages: standardise A over the rollout before the actor loss.
        discount_energy_j: None = gamma per decision; E > 0 = gamma per E joules flown (module
            docstring); the rollout then passes each step's energy.
    """

    gamma: UnitInterval = 0.9
    value_lambda: UnitInterval = 0.8
    gae_lambda: UnitInterval = 0.95
    entropy_coef: NonNegative = 0.01
    value_coef: NonNegative = 0.5
    valid_invalid_weight: NonNegative = 0.1
    valid_valid_weight: NonNegative = 0.001
    normalize_advantages: Flag = False
    discount_energy_j: Positive | None = None

    @classmethod
    def from_dict(cls, data: typing.Mapping[str, Any], where: str = "") -> LossConfig:
        return load_config(cls, data, where)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _check_same(**arrays: Tensor) -> tuple[int, int]:
    shapes = {k: tuple(v.shape) for k, v in arrays.items()}
    first = next(iter(shapes.values()))
    if len(first) != 2 or any(s != first for s in shapes.values()):
        raise ValueError(f"expected (T, N) arrays of one shape, got {shapes}")
    return first[0], first[1]


def lambda_returns(rewards: Tensor, next_values: Tensor, ends: Tensor, gamma: float | Tensor,
                   lam: float) -> Tensor:
    """(T, N) lambda-returns G_t (module docstring); ends is bool or 0/1; gamma a number or
    (T, N) per step."""
    T, _ = _check_same(rewards=rewards, next_values=next_values, ends=ends)
    cont = 1.0 - ends.to(rewards.dtype)
    out = torch.empty_like(rewards)
    g = _per_step(gamma, rewards)
    following = next_values[T - 1]
    for t in range(T - 1, -1, -1):
        nv = next_values[t]
        out[t] = rewards[t] + g[t] * (nv + lam * cont[t] * (following - nv))
        following = out[t]
    return out


def gae(rewards: Tensor, values: Tensor, next_values: Tensor, ends: Tensor, gamma: float | Tensor,
        lam: float) -> Tensor:
    """(T, N) generalised advantage estimates A_t (module docstring); gamma a number or (T, N)."""
    T, _ = _check_same(rewards=rewards, values=values, next_values=next_values, ends=ends)
    cont = 1.0 - ends.to(rewards.dtype)
    g = _per_step(gamma, rewards)
    delta = rewards + g * next_values - values
    out = torch.empty_like(rewards)
    acc = torch.zeros_like(rewards[0])
    for t in range(T - 1, -1, -1):
        acc = delta[t] + g[t] * lam * cont[t] * acc
        out[t] = acc
    return out


def _per_step(gamma: float | Tensor, like: Tensor) -> Tensor:
    if isinstance(gamma, Tensor):
        if gamma.shape != like.shape:
            raise ValueError(f"per-step gamma has shape {tuple(gamma.shape)}, "
                             f"the rollout {tuple(like.shape)}")
        return gamma.to(like.dtype)
    return torch.full_like(like, float(gamma))


def step_discounts(config: LossConfig, energy_j: Tensor | None, like: Tensor) -> float | Tensor:
    """gamma per step: the number, or (T, N) gamma ** (energy / discount_energy_j)."""
    if config.discount_energy_j is None:
        return config.gamma
    if energy_j is None:
        raise ValueError("LossConfig.discount_energy_j is set: the rollout must give each step's energy_j")
    if energy_j.shape != like.shape:
        raise ValueError(f"energy_j has shape {tuple(energy_j.shape)}, the rollout {tuple(like.shape)}")
    if not bool(torch.isfinite(energy_j).all()) or bool((energy_j < 0).any()):
        raise ValueError("energy_j must be finite and >= 0 at every step")
    exponent = energy_j.to(like.dtype) / config.discount_energy_j
    return torch.pow(torch.tensor(config.gamma, dtype=like.dtype), exponent)


def masked_logits(logits: Tensor, mask: Tensor) -> Tensor:
    """logits (..., A) with invalid actions (mask false / 0) set to MASKED_LOGIT; ValueError if a
    row has no valid action (a finished search must be reset before deciding)."""
    valid = mask.bool()
    if valid.shape != logits.shape:
        raise ValueError(f"mask shape {tuple(valid.shape)} differs from logits shape {tuple(logits.shape)}")
    if not bool(valid.any(dim=-1).all()):
        raise ValueError("a row of the action mask has no valid action: its search is over, reset it first")
    return logits.masked_fill(~valid, MASKED_LOGIT)


def sample_actions(logits: Tensor, mask: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """(B,) int64 actions drawn from the masked policy (never an invalid one)."""
    probs = torch.softmax(masked_logits(logits, mask), dim=-1)
    return torch.multinomial(probs, 1, generator=generator).squeeze(-1)


def greedy_actions(logits: Tensor, mask: Tensor) -> Tensor:
    """(B,) int64 argmax of the masked logits (the deterministic policy that flies)."""
    return masked_logits(logits, mask).argmax(dim=-1)


def masked_entropy(logits: Tensor, mask: Tensor) -> Tensor:
    """(...,) entropy (nats) of the masked policy; invalid actions contribute nothing."""
    logp = torch.log_softmax(masked_logits(logits, mask), dim=-1)
    return -(logp.exp() * logp).masked_fill(~mask.bool(), 0.0).sum(dim=-1)


def valid_loss(valid_logits: Tensor, mask: Tensor, w_invalid: float, w_valid: float) -> Tensor:
    """The asymmetric binary cross-entropy (module docstring), mean over samples, sum over actions."""
    y = mask.to(valid_logits.dtype)
    per_action = w_invalid * (1.0 - y) * logsigmoid(-valid_logits) + w_valid * y * logsigmoid(valid_logits)
    return -per_action.sum(dim=-1).mean()


class LossTerms(NamedTuple):
    """The loss of one rollout and its parts (scalars; total carries the graph)."""

    total: Tensor
    policy: Tensor
    value: Tensor
    entropy: Tensor
    valid: Tensor
    advantage_mean: Tensor
    return_mean: Tensor


def a3c_loss(config: LossConfig, logits: Tensor, valid_logits: Tensor, values: Tensor, masks: Tensor,
             actions: Tensor, rewards: Tensor, next_values: Tensor, ends: Tensor,
             energy_j: Tensor | None = None) -> LossTerms:
    """The loss of a rollout (module docstring).

    Args:
        logits, valid_logits: (T, N, A) network outputs; masks: (T, N, A) true valid actions.
        values: (T, N) V(s_t) with their graph; actions: (T, N) int64 actions taken.
        rewards, next_values, ends: (T, N) as in the module docstring (next_values detached).
        energy_j: (T, N) energy of each step, J; needed (only) with ``discount_energy_j``.
    """
    nv = next_values.detach()
    gamma = step_discounts(config, energy_j, rewards)
    returns = lambda_returns(rewards, nv, ends, gamma, config.value_lambda)
    adv = gae(rewards, values.detach(), nv, ends, gamma, config.gae_lambda)
    if config.normalize_advantages and adv.numel() > 1:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    logp_all = torch.log_softmax(masked_logits(logits, masks), dim=-1)
    logp = logp_all.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    policy = -(logp * adv).mean()
    value = (returns - values).pow(2).mean()
    entropy = masked_entropy(logits, masks).mean()
    valid = valid_loss(valid_logits, masks, config.valid_invalid_weight, config.valid_valid_weight)
    total = policy + config.value_coef * value - config.entropy_coef * entropy + valid
    return LossTerms(total, policy.detach(), value.detach(), entropy.detach(), valid.detach(),
                     adv.mean(), returns.mean())
